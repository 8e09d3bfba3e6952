//! The training plot of `vla plot` (`training.png`): stacked panels against step, sharing the
//! x axis: loss with the validation loss, action-token accuracy with the validation accuracy,
//! the learning rate, and, when the run has a selection table, closed-loop success per
//! checkpoint step.
//!
//! Drawn like the evaluation's bar charts (`eval::plot`): `plotters` on its bitmap backend,
//! text through the system TrueType font when one is found (else the curves without text),
//! written to a temporary name and renamed.
use super::curves::{Curves, Series};
use crate::eval::plot::draw_legend;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use thiserror::Error;

#[derive(Debug, Error)]
#[error("{path}: {message}")]
pub struct PlotError {
    pub path: std::path::PathBuf,
    pub message: String,
}

const TRAIN: RGBColor = RGBColor(31, 119, 180);
const VAL: RGBColor = RGBColor(255, 127, 14);
const SELECT: RGBColor = RGBColor(44, 160, 44);

/// One line of a panel.
struct Line<'a> {
    label: &'static str,
    points: &'a Series,
    colour: RGBColor,
    /// Draw a dot at every point (sparse series: validation, selection).
    dots: bool,
}

struct Panel<'a> {
    title: &'static str,
    y_label: &'static str,
    lines: Vec<Line<'a>>,
    /// Fixed y range (percent panels); else from the data.
    y_range: Option<(f64, f64)>,
}

/// The y range of `lines` with 5% margins (a flat or empty series gets a unit range).
fn y_range(lines: &[Line<'_>]) -> (f64, f64) {
    let ys = lines.iter().flat_map(|l| l.points.iter().map(|p| p.1));
    let (lo, hi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| (a.min(y), b.max(y)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = if hi > lo { 0.05 * (hi - lo) } else { 0.5 * lo.abs().max(1e-9) };
    (lo - pad, hi + pad)
}

/// Draws the curves (and `selection`, success % per checkpoint step, when given) into `path`.
pub fn training_plot(path: &Path, title: &str, c: &Curves, selection: Option<&Series>) -> Result<(), PlotError> {
    let fail = |message: String| PlotError { path: path.to_path_buf(), message };
    if c.loss.is_empty() && c.val_loss.is_empty() {
        return Err(fail("no loss to plot (metrics.jsonl has no training or validation lines)".into()));
    }
    let mut panels = vec![
        Panel {
            title: "loss",
            y_label: "cross-entropy",
            lines: vec![
                Line { label: "train", points: &c.loss, colour: TRAIN, dots: false },
                Line { label: "validation", points: &c.val_loss, colour: VAL, dots: true },
            ],
            y_range: None,
        },
        Panel {
            title: "action-token accuracy",
            y_label: "accuracy",
            lines: vec![
                Line { label: "train", points: &c.accuracy, colour: TRAIN, dots: false },
                Line { label: "validation", points: &c.val_accuracy, colour: VAL, dots: true },
            ],
            y_range: Some((0.0, 1.0)),
        },
        Panel {
            title: "learning rate",
            y_label: "lr",
            lines: vec![Line { label: "lr", points: &c.lr, colour: TRAIN, dots: false }],
            y_range: None,
        },
    ];
    if let Some(s) = selection {
        panels.push(Panel {
            title: "closed-loop success per checkpoint (selection)",
            y_label: "success (%)",
            lines: vec![Line { label: "success", points: s, colour: SELECT, dots: true }],
            y_range: Some((0.0, 100.0)),
        });
    }
    let x_max = c.last_step().max(selection.and_then(|s| s.iter().map(|p| p.0).max()).unwrap_or(0)).max(1) as f64;
    let (w, h) = (900u32, 260 * panels.len() as u32 + 40);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
        let text = crate::eval::plot::font_ready();
        let body = if text {
            root.titled(title, ("sans-serif", 18)).map_err(|e| fail(e.to_string()))?
        } else {
            root.margin(40, 0, 0, 0)
        };
        for (area, p) in body.split_evenly((panels.len(), 1)).iter().zip(&panels) {
            draw_panel(area, p, x_max, text).map_err(|e| fail(e.to_string()))?;
        }
        root.present().map_err(|e| fail(e.to_string()))?;
    }
    let tmp = path.with_extension("png.tmp");
    image::save_buffer_with_format(&tmp, &buf, w, h, image::ExtendedColorType::Rgb8, image::ImageFormat::Png)
        .map_err(|e| fail(e.to_string()))?;
    std::fs::rename(&tmp, path).map_err(|e| fail(e.to_string()))
}

type DrawResult = std::result::Result<(), Box<dyn std::error::Error>>;

/// A step-axis tick: a whole number of steps ("1000", not plotters' default "1000.0"), in
/// thousands ("12.5k") from 10,000 on, where the full number crowds its neighbours.
fn step_label(v: f64) -> String {
    if v.abs() >= 10_000.0 {
        let k = format!("{:.1}", v / 1000.0);
        format!("{}k", k.strip_suffix(".0").unwrap_or(&k))
    } else {
        format!("{v:.0}")
    }
}

/// A value-axis tick: small magnitudes (learning rates) in e-notation, the rest to three decimals
/// without trailing zeros ("4.5", "100", "0.35").
fn value_label(v: f64) -> String {
    if v.abs() < 1e-2 && v != 0.0 {
        return format!("{v:.1e}");
    }
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.into()
    }
}

fn draw_panel(area: &DrawingArea<BitMapBackend<'_>, Shift>, p: &Panel<'_>, x_max: f64, text: bool) -> DrawResult {
    let (lo, hi) = p.y_range.unwrap_or_else(|| y_range(&p.lines));
    let mut b = ChartBuilder::on(area);
    b.margin(10);
    if text {
        b.caption(p.title, ("sans-serif", 15)).x_label_area_size(30).y_label_area_size(70);
    }
    let mut chart = b.build_cartesian_2d(0f64..x_max, lo..hi)?;
    if text {
        chart
            .configure_mesh()
            .light_line_style(RGBColor(238, 238, 238))
            .x_desc("step")
            .x_label_formatter(&|v: &f64| step_label(*v))
            .y_desc(p.y_label)
            .y_label_formatter(&|v: &f64| value_label(*v))
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 14))
            .draw()?;
    }
    let mut labelled = false;
    for l in p.lines.iter().filter(|l| !l.points.is_empty()) {
        let pts: Vec<(f64, f64)> = l.points.iter().map(|&(s, y)| (s as f64, y)).collect();
        let c = l.colour;
        let s = chart.draw_series(std::iter::once(PathElement::new(pts.clone(), c.stroke_width(2))))?;
        if text {
            s.label(l.label).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
            labelled = true;
        }
        if l.dots {
            chart.draw_series(pts.iter().map(|&pt| Circle::new(pt, 3, c.filled())))?;
        }
    }
    if labelled {
        draw_legend(&mut chart, 13)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trainer::curves::parse_metrics;

    #[test]
    fn step_ticks_are_whole_steps_and_thousands_from_ten_thousand() {
        assert_eq!(step_label(0.0), "0");
        assert_eq!(step_label(1000.0), "1000");
        assert_eq!(step_label(2500.4), "2500");
        assert_eq!(step_label(10_000.0), "10k");
        assert_eq!(step_label(12_500.0), "12.5k");
        assert_eq!(step_label(28_000.0), "28k");
    }

    #[test]
    fn value_ticks_drop_trailing_zeros_and_keep_small_rates_in_e_notation() {
        assert_eq!(value_label(4.5), "4.5");
        assert_eq!(value_label(100.0), "100");
        assert_eq!(value_label(0.35), "0.35");
        assert_eq!(value_label(0.0), "0");
        assert_eq!(value_label(-0.0001), "-1.0e-4");
        assert_eq!(value_label(1e-3), "1.0e-3");
        assert_eq!(value_label(20.0), "20");
    }

    #[test]
    fn a_small_metrics_file_becomes_a_png_with_a_selection_panel_when_given() {
        let d = tempfile::tempdir().unwrap();
        let mut text = String::new();
        for s in 1..=20u64 {
            text += &format!(
                "{{\"step\":{s},\"loss\":{},\"action_token_accuracy\":{},\"lr\":{}}}\n",
                5.0 / s as f64,
                0.04 * s as f64,
                1e-4 * s as f64
            );
            if s % 5 == 0 {
                text += &format!(
                    "{{\"step\":{s},\"val_loss\":{},\"val_action_token_accuracy\":{}}}\n",
                    6.0 / s as f64,
                    0.03 * s as f64
                );
            }
        }
        text += "{\"step\":21,\"lo"; // cut short
        let c = parse_metrics(&text).unwrap();
        let p = d.path().join("training.png");
        training_plot(&p, "run", &c, None).unwrap();
        let img = image::open(&p).unwrap().to_rgb8();
        let has = |c: RGBColor| img.pixels().any(|p| p.0 == [c.0, c.1, c.2]);
        assert!(has(TRAIN) && has(VAL) && !has(SELECT));
        assert_eq!(img.height(), 260 * 3 + 40);
        let sel = vec![(10, 40.0), (20, 55.0)];
        training_plot(&p, "run", &c, Some(&sel)).unwrap();
        let img = image::open(&p).unwrap().to_rgb8();
        assert_eq!(img.height(), 260 * 4 + 40);
        assert!(img.pixels().any(|p| p.0 == [SELECT.0, SELECT.1, SELECT.2]));
        assert!(training_plot(&p, "run", &Curves::default(), None).is_err());
    }
}
