//! The compiled-scene cache (`crates/sim/python/vla_scene_cache.py`) in the real simulator: the
//! first open of a scene compiles its MJCF and keeps the model as an mjb file, later opens load
//! it, and neither the model nor anything simulated or drawn from it changes. The model check
//! runs in the venv's own interpreter (`mj_saveModel` of the compiled and of the loaded model,
//! byte for byte); the episode check runs through `LocalEnv`, a compiled and a cached scene side
//! by side, with every state, frame and recorded MJCF compared; a damaged cache file is
//! replaced, not trusted; a one-off scene (an APA graft's) is kept only when opened again.
use sim::{Env, EnvOptions, LocalEnv, Reset};
use std::path::Path;
use test_support::venv;

const SUITE: &str = "libero_spatial";
const TASK: &str = "pick_up_the_black_bowl_next_to_the_plate_and_place_it_on_the_plate";

fn mjb_files(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut v: Vec<_> =
        std::fs::read_dir(dir).map(|r| r.filter_map(|e| e.ok().map(|e| e.path())).collect()).unwrap_or_default();
    v.retain(|p| p.extension().is_some_and(|e| e == "mjb"));
    v.sort();
    v
}

/// In a fresh interpreter: open the scene twice through the bridge and compare the models as
/// the cache hands them over (compiled on the first open, loaded on the second), as mjb bytes.
/// (After the opens the models differ on purpose: each reset re-places the fixtures.)
const MODEL_CHECK: &str = r#"
import os, sys, tempfile
sys.path.insert(0, sys.argv[1])
import mujoco, vla_bridge, vla_scene_cache
def saved(m):
    fd, p = tempfile.mkstemp(suffix=".mjb"); os.close(fd)
    mujoco.mj_saveModel(m, p, None)
    data = open(p, "rb").read(); os.remove(p); return data
handed = []
compile_model = vla_scene_cache.compile_model
def recorded(xml):
    m, k = compile_model(xml); handed.append(saved(m)); return m, k
vla_scene_cache.compile_model = recorded
for _ in range(2):
    vla_bridge.Bridge(sys.argv[2], sys.argv[3], fast_render=True).close()
print("stats", vla_scene_cache.stats, "models", len(handed), "bytes", len(handed[0]))
assert vla_scene_cache.stats["misses"] == 1 and vla_scene_cache.stats["hits"] == 1, vla_scene_cache.stats
assert len(handed) == 2 and handed[0] == handed[1], "the cached model saves to other bytes than the compiled one"
print("model bytes equal")
# A one-off scene: its first miss leaves a marker and no model, its second keeps the model.
before = dict(vla_scene_cache.stats)
xml = '<mujoco><worldbody><geom name="one_off" size="0.1"/></worldbody></mujoco>'
for n in (1, 2):
    with vla_scene_cache.one_off():
        compile_model(xml)
    writes = vla_scene_cache.stats["writes"] - before["writes"]
    assert writes == n - 1, f"one-off open {n}: {writes} writes"
print("one-off scene kept at its second open")
"#;

#[test]
#[ignore = "needs scripts/setup.sh (LIBERO venv)"]
fn a_cached_scene_is_the_compiled_scene() {
    venv::require();
    let root = tempfile::tempdir().unwrap();
    let py_dir = root.path().join("python-run");
    let rust_dir = root.path().join("rust-run");

    // The model itself, in the venv's interpreter.
    let bridge_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("python");
    let out = venv::command(venv::python())
        .args(["-c", MODEL_CHECK])
        .arg(&bridge_dir)
        .args([SUITE, TASK])
        .env("VLA_SCENE_CACHE", &py_dir)
        .env("MUJOCO_GL", "egl")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    assert!(out.status.success(), "model check failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(mjb_files(&py_dir).len(), 2, "the scene and the one-off scene, one cache file each");

    // States and frames, through the Rust side. The embedded interpreter reads the variable when
    // it starts, which is at the first open below (this binary's only test).
    // SAFETY: set before any thread of this test binary reads the environment.
    unsafe { std::env::set_var("VLA_SCENE_CACHE", &rust_dir) };
    let opts = EnvOptions { image_size: 128, wrist: true, fast_render: true, ..Default::default() };
    let mut compiled = LocalEnv::open(SUITE, TASK, &opts).unwrap();
    let files = mjb_files(&rust_dir);
    assert_eq!(files.len(), 1, "the first open keeps its compiled model");
    let mut cached = LocalEnv::open(SUITE, TASK, &opts).unwrap();
    assert_eq!(mjb_files(&rust_dir), files, "the second open loads the kept model");
    for i in [0, 3] {
        let (a, b) = (compiled.reset(&Reset::Init(i)).unwrap(), cached.reset(&Reset::Init(i)).unwrap());
        assert!(a.agentview == b.agentview && a.wrist == b.wrist, "init {i}: reset frames differ");
        for t in 0..6 {
            let act = [0.4, -0.3, -0.5, 0.0, 0.1, 0.0, if t < 3 { -1.0 } else { 1.0 }];
            let (x, y) = (compiled.step(&act).unwrap(), cached.step(&act).unwrap());
            assert!(x.obs.agentview == y.obs.agentview, "init {i}, step {t}: agentview differs");
            assert!(x.obs.wrist == y.obs.wrist, "init {i}, step {t}: wrist differs");
        }
        assert_eq!(compiled.get_state().unwrap(), cached.get_state().unwrap(), "init {i}: states differ");
    }
    // The MJCF a demo records (robosuite's `get_xml`, MuJoCo's last parsed XML updated from the
    // live model) is the same, although the cached scene parsed no XML of its own.
    let (xa, xb) = (cached.model_xml().unwrap(), compiled.model_xml().unwrap());
    assert!(xa.contains("<mujoco") && xa == xb, "the cached scene records another MJCF");
    drop(cached);

    // A damaged file is dropped and the scene compiled again.
    std::fs::write(&files[0], b"not an mjb file").unwrap();
    let mut again = LocalEnv::open(SUITE, TASK, &opts).unwrap();
    let len = std::fs::metadata(&files[0]).map(|m| m.len()).unwrap_or(0);
    assert!(len > 1_000_000, "the damaged cache file was not rewritten ({len} bytes)");
    let (a, b) = (compiled.reset(&Reset::Init(1)).unwrap(), again.reset(&Reset::Init(1)).unwrap());
    assert!(a.agentview == b.agentview, "the scene compiled after a damaged file draws differently");
}
