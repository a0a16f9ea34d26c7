//! Pictures people would rather look at than read: the ROC and
//! precision-recall curves of an evaluation, and a bar chart of a benchmark.
//! PNG through `plotters`, text in the DejaVu Sans font shipped in `assets/`.
#![warn(missing_docs)]

use std::path::Path;

use plotters::prelude::*;

use crate::error::{Error, Result};
use crate::metrics::{Curves, Metrics};

const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The bytes are a valid TrueType font compiled into the binary.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

fn plot_err(path: &Path) -> impl Fn(String) -> Error + '_ {
    move |e| Error::data(path, format!("cannot draw the chart: {e}"))
}

/// Draws into an RGB buffer and writes it as PNG with an atomic write.
fn render(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>) -> Result<()>,
) -> Result<()> {
    crate::io::check_output_path(path)?;
    register_font();
    let mut rgb = vec![0u8; (size.0 * size.1 * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        root.fill(&WHITE)
            .map_err(|e| plot_err(path)(e.to_string()))?;
        draw(root.clone())?;
        root.present().map_err(|e| plot_err(path)(e.to_string()))?;
    }
    let img = image::RgbImage::from_raw(size.0, size.1, rgb)
        .ok_or_else(|| plot_err(path)("buffer size".into()))?;
    let mut png = std::io::Cursor::new(Vec::new());
    img.write_to(&mut png, image::ImageFormat::Png)
        .map_err(|e| plot_err(path)(e.to_string()))?;
    crate::io::write_atomically(path, png.get_ref())
}

/// The series legend, in the one style both charts use.
fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    at: SeriesLabelPosition,
) -> std::result::Result<(), String> {
    chart
        .configure_series_labels()
        .position(at)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(|x| x.to_string())
}

/// ROC (left) and precision-recall (right) curves, each with the operating
/// point at p = 0.5 marked, and the metrics in the titles.
pub fn roc_pr(path: &Path, title: &str, c: &Curves, m: &Metrics) -> Result<()> {
    let e = plot_err(path);
    render(path, (1200, 620), |root| {
        let root = root
            .titled(title, ("sans-serif", 22))
            .map_err(|x| e(x.to_string()))?;
        let (left, right) = root.split_horizontally(600);
        let panels = [
            (
                left,
                format!(
                    "ROC (ROC AUC {:.3}; balanced accuracy {:.3})",
                    m.roc_auc, m.balanced_accuracy
                ),
                "false-positive rate",
                "true-positive rate (recall)",
                &c.roc,
                c.roc_at_half,
                Some(vec![(0.0, 0.0), (1.0, 1.0)]),
            ),
            (
                right,
                format!("precision-recall (F1 {:.3} at 0.5)", m.f1),
                "recall",
                "precision",
                &c.pr,
                c.pr_at_half,
                Some(vec![
                    (0.0, m.positives as f64 / m.samples.max(1) as f64),
                    (1.0, m.positives as f64 / m.samples.max(1) as f64),
                ]),
            ),
        ];
        for (area, caption, xl, yl, pts, op, chance) in panels {
            let mut chart = ChartBuilder::on(&area)
                .caption(caption, ("sans-serif", 16))
                .margin(16)
                .x_label_area_size(44)
                .y_label_area_size(56)
                .build_cartesian_2d(0f64..1f64, 0f64..1.02f64)
                .map_err(|x| e(x.to_string()))?;
            chart
                .configure_mesh()
                .x_desc(xl)
                .y_desc(yl)
                .label_style(("sans-serif", 13))
                .draw()
                .map_err(|x| e(x.to_string()))?;
            if let Some(ch) = chance {
                chart
                    .draw_series(LineSeries::new(ch, ShapeStyle::from(&BLACK.mix(0.35))))
                    .map_err(|x| e(x.to_string()))?
                    .label("chance")
                    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.mix(0.35)));
            }
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), BLUE.stroke_width(2)))
                .map_err(|x| e(x.to_string()))?
                .label("model")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLUE.stroke_width(2)));
            chart
                .draw_series(std::iter::once(Circle::new(op, 6, RED.filled())))
                .map_err(|x| e(x.to_string()))?
                .label("operating point p = 0.5")
                .legend(|(x, y)| Circle::new((x + 9, y), 5, RED.filled()));
            legend(&mut chart, SeriesLabelPosition::LowerRight).map_err(&e)?;
        }
        Ok(())
    })
}

/// One bar of a benchmark chart.
#[derive(Clone, Debug)]
pub struct Bar {
    /// Group label on the x axis (preset and batch).
    pub group: String,
    /// Series (backend): one colour each.
    pub series: String,
    /// Bar height (clips/s).
    pub value: f64,
}

/// Grouped bars on a log scale (clip rates span orders of magnitude).
pub fn bars(path: &Path, title: &str, y_label: &str, bars: &[Bar]) -> Result<()> {
    let e = plot_err(path);
    let mut groups: Vec<&str> = Vec::new();
    let mut series: Vec<&str> = Vec::new();
    for b in bars {
        if !groups.contains(&b.group.as_str()) {
            groups.push(&b.group);
        }
        if !series.contains(&b.series.as_str()) {
            series.push(&b.series);
        }
    }
    let positive: Vec<f64> = bars.iter().map(|b| b.value).filter(|v| *v > 0.0).collect();
    let lo = positive
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
        .min(1.0)
        / 2.0;
    let hi = positive.iter().copied().fold(0.0, f64::max).max(1.0) * 3.0;
    let width = (groups.len() as u32 * 110).clamp(640, 2400);
    render(path, (width, 560), |root| {
        let n = groups.len().max(1) as f64;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(16)
            .x_label_area_size(90)
            .y_label_area_size(70)
            .build_cartesian_2d(0f64..n, (lo..hi).log_scale())
            .map_err(|x| e(x.to_string()))?;
        let names = groups.clone();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(groups.len() * 2 + 1)
            .x_label_formatter(&move |x| {
                let i = x.floor() as usize;
                if (x - x.floor() - 0.5).abs() < 0.01 && i < names.len() {
                    names[i].to_string()
                } else {
                    String::new()
                }
            })
            .y_desc(y_label)
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(|x| e(x.to_string()))?;
        let colours = [BLUE, RED, GREEN, MAGENTA, CYAN];
        let k = series.len().max(1) as f64;
        for (si, s) in series.iter().enumerate() {
            let colour = colours[si % colours.len()];
            let rects = bars.iter().filter(|b| b.series == *s).filter_map(|b| {
                let g = groups.iter().position(|x| *x == b.group)? as f64;
                let x0 = g + 0.1 + 0.8 * si as f64 / k;
                let x1 = x0 + 0.8 / k;
                Some(Rectangle::new(
                    [(x0, lo), (x1, b.value.max(lo))],
                    colour.filled(),
                ))
            });
            chart
                .draw_series(rects)
                .map_err(|x| e(x.to_string()))?
                .label(*s)
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 14, y + 5)], colour.filled())
                });
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight).map_err(&e)?;
        Ok(())
    })
}
