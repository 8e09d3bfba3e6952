//! ARCHITECTURE.md's code map checked against the tree, both ways, so the map a newcomer reads
//! first cannot drift from the code (no venv, no build products: it reads files only).
//!
//! The rule:
//! 1. **Every path the map names exists.** In the "## Code map" section, each backticked name
//!    that looks like a source path (it ends in `/`, or in `.rs`, `.py`, `.sh`, `.toml`, `.txt`,
//!    `.md`; runtime names with `<...>` are not paths) is looked up relative to its bullet's base
//!    directory, then each parent of that up to the workspace root. A bullet's base is its first
//!    backticked name when that is a directory (`src/graph/`), else its section's root: the path
//!    in the `### ` heading (`crates/model`, `tests/`), or the workspace root for a heading
//!    without one. A name may also be relative to a directory named earlier in its bullet
//!    (`worker/` (`protocol.rs`, ...)). Outside the code map, any `.rs` name must be the tail of
//!    a path in the tree (`augment/rounds.rs`).
//! 2. **Every `.rs` file under `crates/*/src` is named by the map or by its directory.** A file is
//!    covered when the map names it; a crate's `src/lib.rs` always is; a directory's module file (`mod.rs`, or
//!    `D.rs` beside a directory `D/`) is covered when the map names the directory or a file in it;
//!    and the files of a directory the map names as a whole (it names the directory and none of
//!    the files directly in it, like `tasks/`) are covered by it. A directory whose files the map
//!    lists (`src/engine/`) must list every one of them, so a new file needs its line.
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// A backticked name in the map, with the ARCHITECTURE.md line it is on and the directories it
/// may be relative to (nearest first).
struct Name {
    text: String,
    line: usize,
    bases: Vec<PathBuf>,
}

/// A bullet of the map: its first line (for messages) and its base directory.
struct Bullet {
    line: usize,
    first_line: String,
    section: String,
    base: PathBuf,
}

fn backticked(s: &str) -> Vec<String> {
    s.split('`').skip(1).step_by(2).map(str::to_string).collect()
}

fn is_path(t: &str) -> bool {
    let ok_chars = t.chars().all(|c| c.is_ascii_alphanumeric() || "_.-/".contains(c));
    let ext = [".rs", ".py", ".sh", ".toml", ".txt", ".md"].iter().any(|e| t.ends_with(e));
    ok_chars && !t.is_empty() && (t.ends_with('/') || ext) && !t.starts_with('.')
}

/// `dir` and its parents up to `root`, nearest first.
fn ancestors(root: &Path, dir: &Path) -> Vec<PathBuf> {
    let mut v = vec![];
    let mut d = dir.to_path_buf();
    loop {
        v.push(d.clone());
        if d == root || !d.pop() || !d.starts_with(root) {
            break;
        }
    }
    if v.last().map(|p| p != root).unwrap_or(true) {
        v.push(root.to_path_buf());
    }
    v
}

/// The names and bullets of the "## Code map" section, and the `.rs` names elsewhere.
fn parse(root: &Path, md: &str) -> (Vec<Name>, Vec<Bullet>, Vec<(usize, String)>) {
    let (mut names, mut bullets, mut elsewhere) = (vec![], vec![], vec![]);
    let (mut in_map, mut section, mut section_root) = (false, String::new(), root.to_path_buf());
    let mut base = root.to_path_buf();
    // Directories named earlier in the current bullet: `worker/` (`protocol.rs`, ...).
    let mut named_dirs: Vec<PathBuf> = vec![];
    for (i, line) in md.lines().enumerate() {
        let n = i + 1;
        if let Some(h) = line.strip_prefix("## ") {
            in_map = h.trim() == "Code map";
            continue;
        }
        if !in_map {
            for t in backticked(line) {
                if t.ends_with(".rs") && is_path(&t) {
                    elsewhere.push((n, t));
                }
            }
            continue;
        }
        if let Some(h) = line.strip_prefix("### ") {
            section = h.to_string();
            section_root = match backticked(h).first() {
                Some(p) if is_path(p) || root.join(p).is_dir() => root.join(p.trim_end_matches('/')),
                _ => root.to_path_buf(),
            };
            base = section_root.clone();
            continue;
        }
        let ticks = backticked(line);
        if line.starts_with("- ") || line.trim().is_empty() {
            named_dirs.clear();
        }
        if line.starts_with("- ") {
            base = section_root.clone();
            if let Some(first) = ticks.first() {
                let d = section_root.join(first);
                if first.ends_with('/') && line.starts_with(&format!("- `{first}`")) && d.is_dir() {
                    base = d;
                }
            }
            bullets.push(Bullet {
                line: n,
                first_line: line.to_string(),
                section: section.clone(),
                base: base.clone(),
            });
        } else if line.trim().is_empty() {
            base = section_root.clone();
        }
        for t in ticks.into_iter().filter(|t| is_path(t) && !t.contains('<')) {
            let bases: Vec<PathBuf> = named_dirs.iter().rev().cloned().chain(ancestors(root, &base)).collect();
            if t.ends_with('/') {
                if let Some(d) = bases.iter().map(|b| b.join(t.trim_end_matches('/'))).find(|d| d.is_dir()) {
                    named_dirs.push(d);
                }
            }
            names.push(Name { text: t, line: n, bases });
        }
    }
    (names, bullets, elsewhere)
}

fn rs_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else { return };
    let mut entries: Vec<_> = rd.filter_map(|e| e.ok()).map(|e| e.path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rs_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

fn all_paths(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else { return };
    for p in rd.filter_map(|e| e.ok()).map(|e| e.path()) {
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if name.starts_with('.') || name == "target" || name == "runs" || name == "data" {
            continue;
        }
        if p.is_dir() {
            all_paths(&p, out);
        }
        out.push(p);
    }
}

/// Every problem of `md` against the tree at `root`, one message per line to fix.
fn check(root: &Path, md: &str) -> Vec<String> {
    let (names, bullets, elsewhere) = parse(root, md);
    let mut problems = vec![];
    let (mut files, mut dirs) = (BTreeSet::new(), BTreeSet::new());
    for n in &names {
        let hit = n.bases.iter().map(|b| b.join(n.text.trim_end_matches('/'))).find(|p| {
            if n.text.ends_with('/') {
                p.is_dir()
            } else {
                p.is_file()
            }
        });
        match hit {
            Some(p) if n.text.ends_with('/') => {
                dirs.insert(p);
            }
            Some(p) => {
                files.insert(p);
            }
            None => problems.push(format!(
                "ARCHITECTURE.md:{}: the code map names `{}`, which is not in the tree (looked in {}): \
                 fix the name or remove it",
                n.line,
                n.text,
                n.bases.iter().map(|b| rel(root, b)).collect::<Vec<_>>().join(", ")
            )),
        }
    }
    for b in &bullets {
        dirs.insert(b.base.clone());
    }
    let mut tree = vec![];
    all_paths(root, &mut tree);
    for (line, t) in elsewhere {
        let tail: PathBuf = t.trim_end_matches('/').split('/').collect();
        if !root.join(&tail).exists() && !tree.iter().any(|p| p.ends_with(&tail)) {
            problems.push(format!("ARCHITECTURE.md:{line}: `{t}` is no file of the tree: fix the name or remove it"));
        }
    }
    let mut sources = vec![];
    for krate in std::fs::read_dir(root.join("crates")).map(|r| r.filter_map(|e| e.ok()).collect()).unwrap_or(vec![]) {
        rs_files(&krate.path().join("src"), &mut sources);
    }
    let itemised = |d: &Path| files.iter().any(|f| f.parent() == Some(d));
    for f in sources {
        let dir = f.parent().unwrap_or(root).to_path_buf();
        let stem = f.file_stem().and_then(|s| s.to_str()).unwrap_or("");
        let module_dir = if stem == "mod" { Some(dir.clone()) } else { Some(dir.join(stem)).filter(|d| d.is_dir()) };
        let covered = files.contains(&f)
            || stem == "lib" && dir.ends_with("src")
            || module_dir.as_ref().is_some_and(|d| dirs.contains(d) || itemised(d))
            || (dirs.contains(&dir) && !dir.ends_with("src") && !itemised(&dir));
        if covered {
            continue;
        }
        let krate = f.strip_prefix(root.join("crates")).ok().and_then(|p| p.components().next());
        let krate = krate.map(|c| c.as_os_str().to_string_lossy().to_string()).unwrap_or_default();
        let host = bullets
            .iter()
            .filter(|b| b.section.contains(&format!("crates/{krate}")) && dir.starts_with(&b.base))
            .max_by_key(|b| b.base.components().count());
        let name = f.strip_prefix(&dir).map(|p| p.display().to_string()).unwrap_or_default();
        problems.push(match host {
            Some(b) => {
                let under = |p: &Path| p.strip_prefix(&b.base).map(|p| p.display().to_string()).unwrap_or_default();
                let what = match &module_dir {
                    Some(d) => format!("`{}/` (what the directory holds)", under(d)),
                    None if dir != b.base && !dirs.contains(&dir) => {
                        format!("`{}` (what it holds), or `{}/` for the whole directory,", under(&f), under(&dir))
                    }
                    None => format!("`{}` (what it holds)", under(&f)),
                };
                format!(
                    "{} is not in ARCHITECTURE.md's code map: add {what} to the bullet at ARCHITECTURE.md:{} \
                     (section \"### {}\", names relative to {}):\n    {}",
                    rel(root, &f),
                    b.line,
                    b.section,
                    rel(root, &b.base),
                    b.first_line.chars().take(100).collect::<String>()
                )
            }
            None => format!(
                "{} is not in ARCHITECTURE.md's code map, which has no section for crates/{krate}: add \
                 `### \\`crates/{krate}\\` — what it is` under \"## Code map\" with a `- \\`src/\\` (top level): ...` \
                 bullet naming `{name}`",
                rel(root, &f)
            ),
        });
    }
    problems
}

fn rel(root: &Path, p: &Path) -> String {
    let r = p.strip_prefix(root).unwrap_or(p).display().to_string();
    if r.is_empty() {
        "the workspace root".into()
    } else {
        r
    }
}

#[test]
fn the_code_map_names_every_source_file_and_only_files_that_exist() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let md = std::fs::read_to_string(root.join("ARCHITECTURE.md")).expect("reading ARCHITECTURE.md");
    let (names, bullets, _) = parse(&root, &md);
    assert!(names.len() > 100 && bullets.len() > 20, "the code map was not found in ARCHITECTURE.md");
    let problems = check(&root, &md);
    assert!(problems.is_empty(), "ARCHITECTURE.md's code map and the tree disagree:\n{}", problems.join("\n"));
}

/// The checker on a made-up tree: it reports a stale name and an unnamed file, and a directory
/// named as a whole covers its files while a listed one does not.
#[test]
fn the_check_reports_stale_names_and_unnamed_files() {
    let t = tempfile::tempdir().unwrap();
    let root = t.path();
    for f in ["crates/k/src/lib.rs", "crates/k/src/a.rs", "crates/k/src/new.rs", "crates/k/src/whole/x.rs"] {
        std::fs::create_dir_all(root.join(f).parent().unwrap()).unwrap();
        std::fs::write(root.join(f), "").unwrap();
    }
    for f in ["crates/k/src/listed/mod.rs", "crates/k/src/listed/one.rs", "crates/k/src/listed/two.rs"] {
        std::fs::create_dir_all(root.join(f).parent().unwrap()).unwrap();
        std::fs::write(root.join(f), "").unwrap();
    }
    let md = "# A\n\n## Code map\n\n### `crates/k` — k\n\n- `src/` (top level): `a.rs`, `gone.rs`, `whole/`.\n\
              - `src/listed/`: `one.rs`.\n\n## Other\n\n`listed/one.rs` and `nowhere.rs`.\n";
    let p = check(root, md);
    let has = |s: &str| p.iter().any(|m| m.contains(s));
    assert!(has("ARCHITECTURE.md:7: the code map names `gone.rs`"), "{p:#?}");
    assert!(has("crates/k/src/new.rs is not in ARCHITECTURE.md's code map: add `new.rs` (what it holds)"), "{p:#?}");
    assert!(has("crates/k/src/listed/two.rs is not in ARCHITECTURE.md's code map: add `two.rs`"), "{p:#?}");
    assert!(has("ARCHITECTURE.md:12: `nowhere.rs` is no file of the tree"), "{p:#?}");
    assert_eq!(p.len(), 4, "{p:#?}");
}
