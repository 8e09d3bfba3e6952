//! The manual holds together (no venv, no build products: it reads files only):
//! - every relative link of README.md, ARCHITECTURE.md, the user guide (`docs/guide/`), the model
//!   notes and the crate and model READMEs points at a file that exists, and a `#anchor` at a
//!   heading of it (GitHub's rule: lower case, punctuation dropped, spaces to `-`);
//! - each shipped policy's README.md is its notes file (`docs/core-full.md`, `docs/pretrain.md`,
//!   the `--notes` of `vla export`) followed by the provenance table the export writes, so editing
//!   the notes without the README (or the other way round) is caught, and a re-export writes the
//!   README that is committed.
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("reading {}: {e}", p.display()))
}

/// The markdown files this test covers.
fn manual(root: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = ["README.md", "ARCHITECTURE.md", "docs/core-full.md", "docs/pretrain.md"]
        .iter()
        .map(|f| root.join(f))
        .collect();
    for dir in ["docs/guide", "models", "crates"] {
        let Ok(rd) = std::fs::read_dir(root.join(dir)) else { continue };
        for e in rd.filter_map(|e| e.ok()) {
            let p = e.path();
            if p.is_dir() && p.join("README.md").is_file() {
                v.push(p.join("README.md"));
            } else if p.extension().is_some_and(|x| x == "md") {
                v.push(p);
            }
        }
    }
    v.sort();
    v
}

/// GitHub's anchor of a heading line.
fn anchor(heading: &str) -> String {
    let t = heading.trim_start_matches('#').trim().to_lowercase();
    t.chars()
        .filter(|c| c.is_alphanumeric() || *c == '-' || *c == '_' || *c == ' ')
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

/// The `(target)` of every `[text](target)` outside code blocks, with its line.
fn links(md: &str) -> Vec<(usize, String)> {
    let mut out = vec![];
    let mut fence = false;
    for (i, line) in md.lines().enumerate() {
        if line.starts_with("```") {
            fence = !fence;
        }
        if fence {
            continue;
        }
        let mut rest = line;
        while let Some(at) = rest.find("](") {
            let tail = &rest[at + 2..];
            let Some(end) = tail.find(')') else { break };
            out.push((i + 1, tail[..end].to_string()));
            rest = &tail[end..];
        }
    }
    out
}

#[test]
fn every_link_of_the_manual_resolves() {
    let root = root();
    let files = manual(&root);
    assert!(files.len() >= 10, "the manual was not found: {files:?}");
    let mut bad = vec![];
    for f in &files {
        for (line, link) in links(&read(f)) {
            if link.starts_with("http://") || link.starts_with("https://") || link.starts_with("mailto:") {
                continue;
            }
            let (path, anc) = link.split_once('#').unwrap_or((&link, ""));
            let target = if path.is_empty() { f.clone() } else { f.parent().unwrap().join(path) };
            let shown = format!("{}:{line}: ({link})", f.strip_prefix(&root).unwrap().display());
            if !target.exists() {
                bad.push(format!("{shown}: {} does not exist", target.display()));
            } else if !anc.is_empty() && target.extension().is_some_and(|x| x == "md") {
                let heads: Vec<String> = read(&target).lines().filter(|l| l.starts_with('#')).map(anchor).collect();
                if !heads.iter().any(|h| h == anc) {
                    bad.push(format!("{shown}: no heading of {} has the anchor #{anc}", target.display()));
                }
            }
        }
    }
    assert!(bad.is_empty(), "broken links:\n{}", bad.join("\n"));
}

#[test]
fn each_shipped_policys_readme_is_its_notes_and_the_provenance() {
    let root = root();
    for (model, notes) in [("core-full", "docs/core-full.md"), ("pretrain", "docs/pretrain.md")] {
        let readme = read(&root.join("models").join(model).join("README.md"));
        let notes_text = read(&root.join(notes));
        let want = format!("{}\n\n## Provenance (written by `vla export`)", notes_text.trim_end());
        assert!(
            readme.starts_with(&want),
            "models/{model}/README.md is not {notes} followed by the provenance table that `vla export --notes \
             {notes}` writes: edit {notes} and copy it over the README's text above \"## Provenance\" (or re-export)"
        );
    }
}

#[test]
fn anchors_and_links_are_read_as_github_does() {
    assert_eq!(anchor("## Fine-tuning: `train.init_from`"), "fine-tuning-traininit_from");
    assert_eq!(anchor("### Checkpoint selection: `vla select`"), "checkpoint-selection-vla-select");
    let md = "see [a](x.md#b) and [c](y.md)\n```\n[no](z.md)\n```\n";
    assert_eq!(links(md), vec![(1, "x.md#b".to_string()), (1, "y.md".to_string())]);
}
