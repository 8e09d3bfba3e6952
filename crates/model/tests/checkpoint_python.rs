//! A checkpoint written by `save_weights` is read by Python's `safetensors.numpy.load_file`
//! with every tensor name and shape of the model's VarMap, and identical values.

use candle_nn::VarMap;
use model::{save_weights, seeded_var_builder, Vla, VlaConfig};
use std::process::Command;

use test_support::venv;

fn python() -> std::path::PathBuf {
    venv::python()
}

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn python_safetensors_reads_every_tensor_with_its_shape() {
    let cfg = VlaConfig { use_wrist: true, use_proprio: true, ..VlaConfig::tiny() };
    let vm = VarMap::new();
    Vla::new(&cfg, seeded_var_builder(&vm, 9)).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.safetensors");
    save_weights(&vm, &path).unwrap();

    let script = r#"
import json, sys
from safetensors.numpy import load_file
t = load_file(sys.argv[1])
print(json.dumps({k: [list(v.shape), str(v.dtype), float(v.astype('float64').sum())] for k, v in t.items()}))
"#;
    let out = Command::new(python()).arg("-c").arg(script).arg(&path).output().unwrap();
    assert!(out.status.success(), "python failed: {}", String::from_utf8_lossy(&out.stderr));
    let seen: std::collections::BTreeMap<String, (Vec<usize>, String, f64)> =
        serde_json::from_slice(&out.stdout).unwrap();

    let data = vm.data().lock().unwrap();
    assert_eq!(seen.len(), data.len(), "python saw {} tensors, the model has {}", seen.len(), data.len());
    for (name, var) in data.iter() {
        let (shape, dtype, sum) = seen.get(name).unwrap_or_else(|| panic!("python did not find `{name}`"));
        assert_eq!(shape.as_slice(), var.dims(), "{name}");
        assert_eq!(dtype, "float32", "{name}");
        let ours: f64 =
            var.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap().iter().map(|&v| v as f64).sum();
        assert!((ours - sum).abs() <= 1e-6 * (1.0 + ours.abs()), "{name}: sum {ours} vs python {sum}");
    }
    for name in ["lm.layers.3.self_attn.qkv_proj.weight", "vision.camera_embed", "proprio.weight", "action_head.weight"]
    {
        assert!(seen.contains_key(name), "missing `{name}`");
    }
}
