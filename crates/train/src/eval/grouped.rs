//! Grouped bar charts as PNG: several series side by side per category, each bar optionally
//! with a 95% interval, e.g. `vla report`'s Fig. 1 (degradation, ours vs the paper's), Fig. 2
//! (demos per task, FULL vs LT) and Fig. 4 (APA vs LT per task). Drawn on `plot::render_png`
//! like the other charts (without a font: the bars and intervals only).
use super::error::{EvalError, Result};
use super::plot::{draw_legend, render_png, DrawResult};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// One series: a value per category (`None`: no bar there) and optional intervals.
#[derive(Debug, Clone)]
pub struct Series {
    pub name: String,
    pub values: Vec<Option<f64>>,
    /// Empty, or one per category.
    pub intervals: Vec<Option<(f64, f64)>>,
}

/// Series colours in order (the paper's Fig. 2: FULL blue, LT yellow/orange).
pub const PALETTE: [RGBColor; 4] =
    [RGBColor(31, 119, 180), RGBColor(255, 127, 14), RGBColor(44, 160, 44), RGBColor(150, 150, 150)];

/// A grouped chart: `categories` along x, one bar per series in each.
#[derive(Debug, Clone)]
pub struct Grouped<'a> {
    pub title: &'a str,
    pub y_label: &'a str,
    pub categories: Vec<String>,
    pub series: Vec<Series>,
    pub y_range: (f64, f64),
    /// Decimals of the value printed above each bar.
    pub decimals: usize,
}

impl Grouped<'_> {
    /// The smallest and largest value or interval end, with 0.
    fn extent(&self) -> (f64, f64) {
        let all = self.series.iter().flat_map(|s| {
            s.values.iter().flatten().copied().chain(s.intervals.iter().flatten().flat_map(|&(l, u)| [l, u]))
        });
        all.fold((0.0f64, 0.0f64), |(a, b), v| (a.min(v), b.max(v)))
    }

    /// A y range holding every value and interval, with 0, a 10% margin below and 25% above
    /// (room for the legend in the upper right corner, clear of the bars).
    pub fn fit_range(&mut self) {
        let (lo, hi) = self.extent();
        let span = (hi - lo).max(1.0);
        self.y_range = (if lo < 0.0 { lo - 0.1 * span } else { 0.0 }, hi + 0.25 * span);
    }

    /// Raises the bottom of the y range to `floor` when it is lower (and shrinks the top margin
    /// to the remaining span), so that one extreme bar (e.g. a −400 % degradation) does not
    /// flatten the others; the bars and intervals below it are cut at the axis, their values
    /// still printed. True when something is cut.
    pub fn cut_below(&mut self, floor: f64) -> bool {
        let cut = self.y_range.0 < floor;
        if cut {
            let hi = self.extent().1;
            self.y_range = (floor, hi + 0.25 * (hi - floor).max(1.0));
        }
        cut
    }

    fn check(&self) -> std::result::Result<(), String> {
        let n = self.categories.len();
        if n == 0 || self.series.is_empty() {
            return Err("nothing to plot".into());
        }
        if self.series.len() > PALETTE.len() {
            return Err(format!("at most {} series", PALETTE.len()));
        }
        for s in &self.series {
            if s.values.len() != n || !(s.intervals.is_empty() || s.intervals.len() == n) {
                return Err(format!("series {:?} has {} values for {n} categories", s.name, s.values.len()));
            }
        }
        Ok(())
    }

    /// Writes the chart to `path`.
    pub fn draw(&self, path: &Path) -> Result<()> {
        self.check().map_err(|message| EvalError::Plot { path: path.to_path_buf(), message })?;
        let (n, k) = (self.categories.len() as u32, self.series.len() as u32);
        let size = ((n * (26 * k + 24) + 160).max(640), 480);
        render_png(path, size, |root, text| self.draw_on(root, text))
    }

    fn draw_on(&self, root: &DrawingArea<BitMapBackend<'_>, Shift>, text: bool) -> DrawResult {
        let (n, k) = (self.categories.len(), self.series.len());
        let (lo, hi) = self.y_range;
        let mut b = ChartBuilder::on(root);
        b.margin(14);
        if text {
            b.caption(self.title, ("sans-serif", 16)).x_label_area_size(30).y_label_area_size(56);
        }
        let mut chart = b.build_cartesian_2d(0f64..n as f64, lo..hi)?;
        if text {
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_labels(1)
                .x_label_formatter(&|_| String::new())
                .light_line_style(RGBColor(238, 238, 238))
                .y_desc(self.y_label)
                .label_style(("sans-serif", 14))
                .axis_desc_style(("sans-serif", 15))
                .draw()?;
        }
        let w = 0.8 / k as f64;
        let x0 = |i: usize, j: usize| i as f64 + 0.1 + j as f64 * w;
        let value_style = TextStyle::from(("sans-serif", 11).into_font()).pos(Pos::new(HPos::Center, VPos::Bottom));
        for (j, s) in self.series.iter().enumerate() {
            let c = PALETTE[j];
            let bars = s.values.iter().enumerate().filter_map(|(i, v)| {
                v.map(|v| Rectangle::new([(x0(i, j) + 0.05 * w, 0.0), (x0(i, j) + 0.95 * w, v.max(lo))], c.filled()))
            });
            let drawn = chart.draw_series(bars)?;
            if text {
                drawn
                    .label(s.name.as_str())
                    .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 14, y + 6)], c.filled()));
            }
            let interval = |i: usize| s.intervals.get(i).copied().flatten();
            chart.draw_series(s.values.iter().enumerate().filter_map(|(i, v)| {
                let (l, u) = interval(i)?;
                let (l, m, u) = (l.max(lo), v.unwrap_or(l).max(lo), u.max(lo));
                Some(ErrorBar::new_vertical(x0(i, j) + 0.5 * w, l, m, u, BLACK.stroke_width(1), 6))
            }))?;
            if text {
                chart.draw_series(s.values.iter().enumerate().filter_map(|(i, v)| {
                    let v = (*v)?;
                    let top = interval(i).map(|(_, u)| u).unwrap_or(v).max(v).max(0.0);
                    let label = format!("{v:.*}", self.decimals);
                    Some(Text::new(label, (x0(i, j) + 0.5 * w, top + 0.015 * (hi - lo)), value_style.clone()))
                }))?;
            }
        }
        if text {
            let style = TextStyle::from(("sans-serif", 14).into_font()).pos(Pos::new(HPos::Center, VPos::Top));
            for (i, c) in self.categories.iter().enumerate() {
                let (px, py) = chart.plotting_area().map_coordinate(&(i as f64 + 0.5, lo));
                root.draw(&Text::new(c.clone(), (px, py + 6), style.clone()))?;
            }
            draw_legend(&mut chart, 14)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grouped_bars_with_intervals_are_drawn_and_bad_shapes_refused() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("g.png");
        let mut g = Grouped {
            title: "t",
            y_label: "%",
            categories: vec!["T1".into(), "T4".into(), "tail".into()],
            series: vec![
                Series {
                    name: "LT".into(),
                    values: vec![Some(50.0), Some(10.0), None],
                    intervals: vec![Some((40.0, 60.0)), None, None],
                },
                Series { name: "APA".into(), values: vec![Some(60.0), Some(-5.0), Some(20.0)], intervals: vec![] },
            ],
            y_range: (0.0, 1.0),
            decimals: 1,
        };
        g.fit_range();
        assert!(g.y_range.0 < -5.0 && g.y_range.1 > 60.0, "{:?}", g.y_range);
        assert!(!g.cut_below(-50.0), "nothing lies below -50");
        assert!(g.cut_below(-2.0) && g.y_range.0 == -2.0 && g.y_range.1 > 60.0, "{:?}", g.y_range);
        g.draw(&p).unwrap();
        let img = image::open(&p).unwrap().to_rgb8();
        let has = |c: RGBColor| img.pixels().any(|p| p.0 == [c.0, c.1, c.2]);
        assert!(has(PALETTE[0]) && has(PALETTE[1]) && !has(PALETTE[2]));
        g.series[1].values.pop();
        let e = g.draw(&p).unwrap_err().to_string();
        assert!(e.contains("APA") && e.contains("g.png"), "{e}");
    }
}
