"""Compiled LIBERO scenes kept on disk, so that a scene compiles once per machine, not once per open.

robosuite turns a task's MJCF text into an mjModel (`MjSim.from_xml_string`) every time a scene
opens: meshes and textures are read and processed, seconds per scene, in every worker process and
every test. The same text always compiles into the same model, so the model is saved in MuJoCo's
binary format (mjb) under a key made of the XML text, the MuJoCo version and the size and mtime
of every file the XML names; a later open with the same key loads the file instead (a fraction of
the time). A scene the caller says may be a one-off (`one_off()`: APA's grafted scenes, each a
unique XML of ~250 MB compiled, opened through a BDDL override) is written at its key's second
miss, not its first: the first leaves an empty marker file (`KEY.seen`), so a scene opened once
and never again costs no write and evicts nothing. Every other scene is written at its first.
`mj_saveModel` writes every array and option of an mjModel, and the model read back saves to
the same bytes (`crates/sim/tests/scene_cache.rs`), so states and frames do not change.

Where: `$VLA_SCENE_CACHE` (a directory, or `off`), else `$XDG_CACHE_HOME/vla-lt/scenes`, else
`~/.cache/vla-lt/scenes`. Size: at most `$VLA_SCENE_CACHE_GB` GiB (default 4; a Core scene is
about 250 MB), the least recently used files removed first. Files are written under a temporary
name and renamed, so concurrent workers never read a partial one; a file that fails to load is
removed and the scene compiled. Any cache error falls back to compiling: the cache can make an
open faster, never make it fail.

robosuite's `get_xml` (the MJCF a LIBERO demo records) is MuJoCo's `mj_saveLastXML`: the last
XML MuJoCo parsed in this process, updated from a live model. A scene loaded from the cache
parsed nothing, and a process with several scenes parsed another one last, so `make_last`
parses a scene's own XML again (once, until another is parsed) before its XML is read.
"""
import contextlib
import hashlib
import os
import re
import sys
import tempfile

_FILE_ATTR = re.compile(r'\bfile="([^"]*)"')
DEFAULT_GB = 4.0
MAX_MARKERS = 4096  # `.seen` files kept, the oldest removed first
stats = {"hits": 0, "misses": 0, "writes": 0, "errors": 0}
_last_parsed = None  # key of the XML MuJoCo parsed last in this process (mj_saveLastXML's source)
_one_off = False  # scenes compiled now are written only at their second miss (`one_off`)


def directory():
    """The cache directory, or None when the cache is off."""
    d = os.environ.get("VLA_SCENE_CACHE")
    if d is not None:
        return None if d.strip().lower() in ("off", "0", "") else d
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "vla-lt", "scenes")


def _limit_bytes():
    try:
        gb = float(os.environ.get("VLA_SCENE_CACHE_GB", DEFAULT_GB))
    except ValueError:
        gb = DEFAULT_GB
    return int(max(gb, 0.0) * (1 << 30))


def key(xml, version):
    """What the compiled model depends on: the text, MuJoCo's version, and each named file."""
    h = hashlib.sha256()
    h.update(version.encode())
    h.update(b"\0")
    h.update(xml.encode())
    for path in sorted(set(_FILE_ATTR.findall(xml))):
        try:
            st = os.stat(path)
            h.update(f"\0{path}\0{st.st_size}\0{st.st_mtime_ns}".encode())
        except OSError:
            h.update(f"\0{path}\0missing".encode())
    return h.hexdigest()


def _warn(msg):
    stats["errors"] += 1
    if stats["errors"] == 1:
        print(f"[vla scene cache] {msg}; compiling instead", file=sys.stderr)


def _listing(d, suffix):
    """(mtime, size, path) of the files in `d` whose names end with `suffix`."""
    files = []
    for name in os.listdir(d):
        if name.endswith(suffix):
            p = os.path.join(d, name)
            try:
                st = os.stat(p)
            except OSError:
                continue
            files.append((st.st_mtime, st.st_size, p))
    return sorted(files)


def _remove(p):
    try:
        os.remove(p)
        return True
    except OSError:
        return False


def _evict(d, keep):
    """Removes the least recently used models until the directory fits its bound, and the
    oldest markers beyond `MAX_MARKERS`."""
    limit = _limit_bytes()
    files = _listing(d, ".mjb")
    total = sum(size for _, size, _ in files)
    for _, size, p in files:
        if total <= limit:
            break
        if p != keep and _remove(p):
            total -= size
    markers = _listing(d, ".seen")
    for _, _, p in markers[: max(len(markers) - MAX_MARKERS, 0)]:
        _remove(p)


def _seen_before(marker):
    """Whether this key missed before (its marker exists); leaves the marker otherwise."""
    if os.path.exists(marker):
        return True
    try:
        with open(marker, "a"):
            pass
    except OSError:
        pass
    return False


def _write(model, d, path):
    """Saves `model` as `path` (under a temporary name, then renamed)."""
    import mujoco

    fd, tmp = tempfile.mkstemp(dir=d, suffix=".mjb.part")
    os.close(fd)
    try:
        mujoco.mj_saveModel(model, tmp, None)
        os.replace(tmp, path)
        stats["writes"] += 1
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _parse(xml, k):
    """Compiles `xml`, which also makes it the XML `mj_saveLastXML` starts from."""
    import mujoco

    global _last_parsed
    model = mujoco.MjModel.from_xml_string(xml)
    _last_parsed = k
    return model


def make_last(xml, k):
    """Makes `xml` (key `k`) the last XML MuJoCo parsed, parsing it again if it is not."""
    if _last_parsed != k:
        _parse(xml, k)


@contextlib.contextmanager
def one_off():
    """Scenes compiled inside are kept only when their key missed before."""
    global _one_off
    before, _one_off = _one_off, True
    try:
        yield
    finally:
        _one_off = before


def compile_model(xml):
    """The mjModel of `xml` and its key: loaded from the cache when it holds this key, else
    compiled (and kept, under `one_off` only when the key missed before)."""
    import mujoco

    k = key(xml, mujoco.__version__)
    d = directory()
    if d is None or _limit_bytes() == 0:
        return _parse(xml, k), k
    path = os.path.join(d, k + ".mjb")
    damaged = False
    if os.path.exists(path):
        try:
            model = mujoco.MjModel.from_binary_path(path)
            os.utime(path)
            stats["hits"] += 1
            return model, k
        except Exception as e:  # a damaged file: drop it and compile (and keep the new one)
            _warn(f"cannot load {path} ({e})")
            damaged = True
            _remove(path)
    model = _parse(xml, k)
    stats["misses"] += 1
    try:
        os.makedirs(d, exist_ok=True)
        marker = os.path.join(d, k + ".seen")
        if not _one_off or damaged or _seen_before(marker):
            _write(model, d, path)
            _remove(marker)
        _evict(d, keep=path)
    except Exception as e:
        _warn(f"cannot write {path} ({e})")
    return model, k


def install():
    """Routes robosuite's scene compilation through the cache (idempotent); each sim keeps its
    XML and key as `vla_scene_xml` for `make_last`."""
    from robosuite.utils import binding_utils

    sim_cls = binding_utils.MjSim
    if getattr(sim_cls.from_xml_string, "_vla_scene_cache", False):
        return

    def from_xml_string(cls, xml):
        model, k = compile_model(xml)
        sim = cls(model)
        sim.vla_scene_xml = (xml, k)
        return sim

    from_xml_string._vla_scene_cache = True
    sim_cls.from_xml_string = classmethod(from_xml_string)
