//! Checkpoints as safetensors files whose tensor names are the VarBuilder paths
//! (`lm.layers.0.self_attn.qkv_proj.weight`, ...). Saving writes a temporary file and renames it;
//! loading first checks the file's header against every VarMap variable (missing tensors, shape
//! or dtype mismatches and extra tensors are reported by name with both shapes), then copies.

use crate::config::VlaConfig;
use crate::error::{ModelError, Result};
use crate::graph::Vla;
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use safetensors::SafeTensors;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ModelError + '_ {
    move |source| ModelError::Io { path: path.to_path_buf(), source }
}

/// The variables of a VarMap, sorted by name.
fn sorted_vars(varmap: &VarMap) -> Result<BTreeMap<String, candle_core::Var>> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| ModelError::Candle(candle_core::Error::Msg("var map lock poisoned".into())))?;
    Ok(data.iter().map(|(k, v)| (k.clone(), v.clone())).collect())
}

/// Writes every variable of `varmap` to `path` (via `<path>.tmp` and a rename).
pub fn save_weights(varmap: &VarMap, path: &Path) -> Result<()> {
    let tensors: HashMap<String, Tensor> =
        sorted_vars(varmap)?.into_iter().map(|(k, v)| (k, v.as_tensor().clone())).collect();
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    candle_core::safetensors::save(&tensors, &tmp)
        .map_err(|e| ModelError::Format { path: tmp.clone(), msg: format!("writing failed: {e}") })?;
    std::fs::rename(&tmp, path).map_err(io_err(path))?;
    tracing::debug!(path = %path.display(), tensors = tensors.len(), "saved weights");
    Ok(())
}

/// Name -> shape of every tensor in a safetensors file.
pub fn tensor_shapes(path: &Path) -> Result<BTreeMap<String, Vec<usize>>> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| ModelError::Format { path: path.to_path_buf(), msg: e.to_string() })?;
    Ok(st.tensors().into_iter().map(|(name, view)| (name, view.shape().to_vec())).collect())
}

/// Loads `path` into the variables of `varmap`, after checking names, shapes and dtypes of all.
pub fn load_weights(varmap: &VarMap, path: &Path) -> Result<()> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| ModelError::Format { path: path.to_path_buf(), msg: e.to_string() })?;
    let vars = sorted_vars(varmap)?;
    let mut values = Vec::with_capacity(vars.len());
    for (name, var) in &vars {
        let expected = var.dims().to_vec();
        let view = st.tensor(name).map_err(|_| ModelError::MissingTensor {
            path: path.to_path_buf(),
            tensor: name.clone(),
            expected: expected.clone(),
        })?;
        if view.shape() != expected.as_slice() {
            return Err(ModelError::ShapeMismatch {
                path: path.to_path_buf(),
                tensor: name.clone(),
                expected,
                found: view.shape().to_vec(),
            });
        }
        if view.dtype() != safetensors::Dtype::F32 {
            return Err(ModelError::DType {
                path: path.to_path_buf(),
                tensor: name.clone(),
                dtype: format!("{:?}", view.dtype()),
            });
        }
        let data: Vec<f32> =
            view.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        values.push((var, Tensor::from_vec(data, expected, &Device::Cpu)?));
    }
    let extra: Vec<String> = st.names().into_iter().filter(|n| !vars.contains_key(*n)).map(str::to_string).collect();
    if !extra.is_empty() {
        let mut names = extra;
        names.sort();
        return Err(ModelError::UnexpectedTensors { path: path.to_path_buf(), names });
    }
    for (var, value) in values {
        var.set(&value)?;
    }
    tracing::debug!(path = %path.display(), tensors = vars.len(), "loaded weights");
    Ok(())
}

/// Builds a model for `cfg` and loads its weights from `path`.
pub fn load_model(cfg: &VlaConfig, path: &Path) -> Result<(VarMap, Vla)> {
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
    let model = Vla::new(cfg, vb)?;
    load_weights(&varmap, path)?;
    Ok((varmap, model))
}

/// Total number of scalar parameters in a VarMap.
pub fn count_params(varmap: &VarMap) -> usize {
    varmap.all_vars().iter().map(|v| v.elem_count()).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::init::seeded_var_builder;

    fn tiny_model(cfg: &VlaConfig, seed: u64) -> VarMap {
        let vm = VarMap::new();
        Vla::new(cfg, seeded_var_builder(&vm, seed)).unwrap();
        vm
    }

    #[test]
    fn save_load_round_trip_restores_every_value() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.safetensors");
        let cfg = VlaConfig::tiny();
        let a = tiny_model(&cfg, 1);
        save_weights(&a, &path).unwrap();
        assert!(!dir.path().join("w.safetensors.tmp").exists());
        let b = tiny_model(&cfg, 2);
        load_weights(&b, &path).unwrap();
        let (va, vb) = (sorted_vars(&a).unwrap(), sorted_vars(&b).unwrap());
        for (name, v) in &va {
            let x = v.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let y = vb[name].as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap();
            assert_eq!(x, y, "{name}");
        }
        assert_eq!(count_params(&a), cfg.num_params());
    }

    #[test]
    fn mismatched_config_names_tensor_and_shapes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.safetensors");
        save_weights(&tiny_model(&VlaConfig::tiny(), 1), &path).unwrap();
        let wider = VlaConfig { mlp_hidden: 128, ..VlaConfig::tiny() };
        let e = load_weights(&tiny_model(&wider, 1), &path).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, ModelError::ShapeMismatch { .. }), "{msg}");
        assert!(msg.contains("mlp.") && msg.contains("[256, 128]") || msg.contains("[128, 256]"), "{msg}");
        let wrist = VlaConfig { use_wrist: true, ..VlaConfig::tiny() };
        let e = load_weights(&tiny_model(&wrist, 1), &path).unwrap_err();
        assert!(e.to_string().contains("vision.camera_embed"), "{e}");
        let fewer = VlaConfig { layers: 3, ..VlaConfig::tiny() };
        let e = load_weights(&tiny_model(&fewer, 1), &path).unwrap_err();
        assert!(e.to_string().contains("lm.layers.3"), "{e}");
    }

    #[test]
    fn unreadable_files_are_reported_with_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("junk.safetensors");
        std::fs::write(&path, b"not a safetensors file").unwrap();
        let e = load_weights(&tiny_model(&VlaConfig::tiny(), 1), &path).unwrap_err();
        assert!(e.to_string().contains("junk.safetensors"), "{e}");
        let e = load_weights(&VarMap::new(), &dir.path().join("missing")).unwrap_err();
        assert!(matches!(e, ModelError::Io { .. }));
    }
}
