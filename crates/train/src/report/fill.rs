//! `vla report --fill docs/results.md`: replaces the text between `<!-- vla-report:NAME -->` and
//! `<!-- /vla-report:NAME -->` with the generated section NAME (`summary`, `table3`,
//! `fig1_degradation`, `fig2_demos`, `fig4_apa`, `verdicts`, `compute`), so a hand-written
//! results page carries exactly the measured numbers and nothing else. Images are linked
//! relative to the filled file. Everything outside the markers is kept byte for byte.
use super::{ReportError, Result, Section};
use std::path::Path;

const OPEN: &str = "<!-- vla-report:";
const CLOSE: &str = "<!-- /vla-report:";

/// The filled text. `image_dir`: the directory of the PNGs as seen from the filled file.
pub fn fill(text: &str, sections: &[Section], image_dir: &str, path: &Path) -> Result<String> {
    let err = |offset: usize, message: String| {
        let line = text[..offset].matches('\n').count() + 1;
        ReportError::Parse { path: path.to_path_buf(), line: Some(line), message }
    };
    let mut out = String::with_capacity(text.len());
    let mut rest = 0usize;
    while let Some(i) = text[rest..].find(OPEN).map(|i| i + rest) {
        let name_end = text[i..].find("-->").map(|j| i + j).ok_or_else(|| err(i, "unterminated marker".into()))?;
        let name = text[i + OPEN.len()..name_end].trim();
        let s = sections.iter().find(|s| s.name == name).ok_or_else(|| {
            let known: Vec<&str> = sections.iter().map(|s| s.name).collect();
            err(i, format!("unknown section {name:?} (known: {})", known.join(", ")))
        })?;
        let close = format!("{CLOSE}{name} -->");
        let body_start = name_end + 3;
        let end = text[body_start..]
            .find(&close)
            .map(|j| body_start + j)
            .ok_or_else(|| err(i, format!("no closing `{close}`")))?;
        out += &text[rest..body_start];
        out += "\n";
        out += &s.body;
        if s.chart.is_some() {
            out += &format!("\n![{}]({}/{}.png)\n", s.title, image_dir.trim_end_matches('/'), s.name);
        }
        out += &close;
        rest = end + close.len();
    }
    out += &text[rest..];
    Ok(out)
}

/// `out` as seen from the directory of `file` when it lies below it, else `out` as given.
pub fn relative_dir(file: &Path, out: &Path) -> String {
    let base = file.parent().unwrap_or(Path::new(""));
    out.strip_prefix(base).unwrap_or(out).display().to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sec(name: &'static str, body: &str) -> Section {
        Section { name, title: "T", body: body.into(), chart: None }
    }

    #[test]
    fn markers_are_replaced_and_the_rest_kept() {
        let p = Path::new("docs/results.md");
        let text = "# R\nintro\n<!-- vla-report:verdicts -->\nold placeholder\n<!-- /vla-report:verdicts -->\ntail\n";
        let got = fill(text, &[sec("verdicts", "| new |\n")], "results", p).unwrap();
        assert_eq!(got, "# R\nintro\n<!-- vla-report:verdicts -->\n| new |\n<!-- /vla-report:verdicts -->\ntail\n");
        // Idempotent: filling again gives the same text.
        assert_eq!(fill(&got, &[sec("verdicts", "| new |\n")], "results", p).unwrap(), got);
        let e = fill("a\n<!-- vla-report:nope -->x<!-- /vla-report:nope -->", &[sec("verdicts", "")], "r", p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("docs/results.md line 2") && e.contains("nope") && e.contains("verdicts"), "{e}");
        let e = fill("<!-- vla-report:verdicts -->x", &[sec("verdicts", "")], "r", p).unwrap_err().to_string();
        assert!(e.contains("no closing"), "{e}");
        assert_eq!(relative_dir(Path::new("docs/results.md"), Path::new("docs/results")), "results");
        assert_eq!(relative_dir(Path::new("docs/results.md"), Path::new("/tmp/x")), "/tmp/x");
    }
}
