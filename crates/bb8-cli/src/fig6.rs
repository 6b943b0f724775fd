//! The accuracy-vs-threshold plot of the BB8 paper's Fig. 6 ("percentages of
//! correctly estimated poses as a function of the distance threshold of the
//! 2D projections metric"), one curve per object plus the pooled recall,
//! with a second panel for the ADD(-S) threshold as a fraction of the
//! object diameter. Drawn with plotters' bitmap backend into an RGB buffer
//! and encoded as PNG by `image`.

use std::sync::OnceLock;

use bb8_data::synth::object_name;
use bb8_eval::{Curve, Report, ADD_CURVE_KEY, PROJ_CURVE_KEY};
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::error::CliError;

/// Width of the PNG \[px\].
pub const PLOT_W_PX: u32 = 1200;
/// Height of the PNG \[px\].
pub const PLOT_H_PX: u32 = 520;

/// The bundled font (DejaVu Sans Mono, assets/fonts/LICENSE.md).
static FONT_TTF: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSansMono.ttf");
/// The family name the font is registered under.
const FONT: &str = "sans-serif";
/// Caption and axis-label font sizes \[px\].
const CAPTION_PT: u32 = 20;
const LABEL_PT: u32 = 15;
/// Line width of an object's curve and of the pooled curve \[px\].
const OBJECT_LINE_PX: u32 = 2;
const POOLED_LINE_PX: u32 = 4;
/// Percent per unit recall.
const PERCENT: f64 = 100.0;

/// Object curve colours (a qualitative palette, distinct on white; the
/// pooled curve is black).
const PALETTE: [RGBColor; 8] = [
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 158, 115),
    RGBColor(213, 94, 0),
    RGBColor(0, 114, 178),
    RGBColor(204, 121, 167),
    RGBColor(170, 170, 0),
    RGBColor(120, 80, 40),
];

/// The pooled curve's colour.
pub const POOLED_RGB: [u8; 3] = [0, 0, 0];

/// Registers the bundled font once (plotters keeps a global font table).
fn register_font() -> Result<(), CliError> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(FONT, FontStyle::Normal, FONT_TTF)
                .map_err(|_| "the bundled font assets/fonts/DejaVuSansMono.ttf is invalid".into())
        })
        .clone()
        .map_err(CliError::input)
}

fn plot_err(e: impl std::fmt::Display) -> CliError {
    CliError::input(format!("drawing the Fig. 6 plot: {e}"))
}

/// One panel: `curve`'s recalls in percent against its thresholds.
struct Panel<'a> {
    curve: &'a Curve,
    caption: &'a str,
    x_desc: &'a str,
    /// Decimals of the x tick labels.
    x_decimals: usize,
}

/// The plot of `report`'s curves ([`PROJ_CURVE_KEY`], [`ADD_CURVE_KEY`]) as
/// PNG bytes, [`PLOT_W_PX`] × [`PLOT_H_PX`]: one curve for each of
/// `objects` (those that were evaluated) and the pooled recall over all
/// targets. Errors when the report has neither curve.
pub fn render_png(report: &Report, objects: &[u32]) -> Result<Vec<u8>, CliError> {
    let mut panels = Vec::new();
    if let Some(c) = report.curve(PROJ_CURVE_KEY) {
        panels.push(Panel {
            curve: c,
            caption: "2D projection (Fig. 6)",
            x_desc: "threshold on the mean 2D projection error [px]",
            x_decimals: 0,
        });
    }
    if let Some(c) = report.curve(ADD_CURVE_KEY) {
        panels.push(Panel {
            curve: c,
            caption: "ADD(-S)",
            x_desc: "threshold on ADD(-S) [fraction of the diameter]",
            x_decimals: 2,
        });
    }
    if panels.is_empty() {
        return Err(CliError::input(
            "the score report has no recall curve to plot",
        ));
    }
    register_font()?;
    let (w, h) = (PLOT_W_PX as usize, PLOT_H_PX as usize);
    let mut rgb = vec![0u8; w * h * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (PLOT_W_PX, PLOT_H_PX)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let areas = root.split_evenly((1, panels.len()));
        for (area, panel) in areas.iter().zip(&panels) {
            draw_panel(area, panel, objects)?;
        }
        root.present().map_err(plot_err)?;
    }
    let img = image::RgbImage::from_raw(PLOT_W_PX, PLOT_H_PX, rgb)
        .ok_or_else(|| plot_err("the pixel buffer has the wrong size"))?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(plot_err)?;
    Ok(png)
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    panel: &Panel<'_>,
    objects: &[u32],
) -> Result<(), CliError>
where
    DB::ErrorType: 'static,
{
    let th = &panel.curve.thresholds;
    let x_max = th.iter().copied().fold(0.0f64, f64::max);
    let x_max = if x_max > 0.0 { x_max } else { 1.0 };
    let mut chart = ChartBuilder::on(area)
        .caption(panel.caption, (FONT, CAPTION_PT))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..x_max, 0.0..PERCENT)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc(panel.x_desc)
        .y_desc("correctly estimated poses [%]")
        .label_style((FONT, LABEL_PT))
        .x_label_formatter(&|x| format!("{x:.*}", panel.x_decimals))
        .y_label_formatter(&|y| format!("{y:.0}"))
        .axis_desc_style((FONT, LABEL_PT))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(plot_err)?;
    let scores = &panel.curve.scores;
    let points = |r: &[f64]| -> Vec<(f64, f64)> {
        th.iter().zip(r).map(|(&x, &y)| (x, PERCENT * y)).collect()
    };
    let shown = scores
        .obj_recalls
        .iter()
        .filter(|(obj, _)| objects.contains(obj));
    for (i, (obj, recalls)) in shown.enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(
                points(recalls),
                color.stroke_width(OBJECT_LINE_PX),
            ))
            .map_err(plot_err)?
            .label(format!("{obj} {}", object_name(*obj)))
            .legend(move |(x, y)| {
                PathElement::new(
                    vec![(x, y), (x + 20, y)],
                    color.stroke_width(OBJECT_LINE_PX),
                )
            });
    }
    let [r, g, b] = POOLED_RGB;
    let pooled = RGBColor(r, g, b);
    chart
        .draw_series(LineSeries::new(
            points(&scores.recalls),
            pooled.stroke_width(POOLED_LINE_PX),
        ))
        .map_err(plot_err)?
        .label("pooled (all targets)")
        .legend(move |(x, y)| {
            PathElement::new(
                vec![(x, y), (x + 20, y)],
                pooled.stroke_width(POOLED_LINE_PX),
            )
        });
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .label_font((FONT, LABEL_PT))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(plot_err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use bb8_eval::MetricScores;
    use std::collections::BTreeMap;

    fn curve(key: &str, thresholds: Vec<f64>, obj: &[(u32, Vec<f64>)], pooled: Vec<f64>) -> Curve {
        Curve {
            thresholds,
            scores: MetricScores {
                key: key.into(),
                tp_counts: vec![0; pooled.len()],
                mean_obj_recalls: pooled.clone(),
                recalls: pooled,
                obj_recalls: obj.iter().cloned().collect::<BTreeMap<_, _>>(),
            },
        }
    }

    fn report(curves: Vec<Curve>) -> Report {
        Report {
            results_name: None,
            scene_ids: vec![],
            im_ids: vec![],
            obj_ids: vec![1, 5],
            ad_symmetric_obj_ids: vec![],
            n_targets: 0,
            n_estimates: 0,
            obj_n_targets: BTreeMap::new(),
            obj_n_estimates: BTreeMap::new(),
            metrics: vec![],
            toolkit_default_rete: None,
            mean_time_per_image_s: None,
            curves,
            config: bb8_eval::EvalConfig::default(),
        }
    }

    #[test]
    fn png_decodes_at_the_plot_size_with_the_curves_drawn() {
        let th: Vec<f64> = (0..=50).map(f64::from).collect();
        let ramp: Vec<f64> = th.iter().map(|t| (t / 25.0).min(1.0)).collect();
        let half: Vec<f64> = th.iter().map(|t| (t / 100.0).min(0.5)).collect();
        let pooled: Vec<f64> = ramp.iter().zip(&half).map(|(a, b)| (a + b) / 2.0).collect();
        let proj = curve(
            PROJ_CURVE_KEY,
            th.clone(),
            &[(1, ramp.clone()), (5, half.clone())],
            pooled.clone(),
        );
        let th_add: Vec<f64> = th.iter().map(|t| t / 100.0).collect();
        let add = curve(ADD_CURVE_KEY, th_add, &[(1, ramp), (5, half)], pooled);
        let png = render_png(&report(vec![proj, add]), &[1, 5]).unwrap();
        let img = image::load_from_memory_with_format(&png, image::ImageFormat::Png)
            .unwrap()
            .to_rgb8();
        assert_eq!(img.dimensions(), (PLOT_W_PX, PLOT_H_PX));
        let count = |c: [u8; 3]| img.pixels().filter(|p| p.0 == c).count();
        // Both objects' colours and the pooled black are drawn in both panels.
        for color in [PALETTE[0], PALETTE[1]] {
            let n = count([color.0, color.1, color.2]);
            assert!(n > 400, "{n} pixels of {color:?}");
        }
        assert!(count(POOLED_RGB) > 2000);
        // The right half (ADD(-S) panel) has curves too.
        let right_colored = img
            .enumerate_pixels()
            .filter(|(x, _, p)| {
                *x > PLOT_W_PX / 2 && p.0 == [PALETTE[0].0, PALETTE[0].1, PALETTE[0].2]
            })
            .count();
        assert!(right_colored > 200, "{right_colored}");
    }

    #[test]
    fn a_report_without_curves_is_an_error() {
        let err = render_png(&report(vec![]), &[1]).unwrap_err();
        assert!(err.to_string().contains("no recall curve"), "{err}");
    }
}
