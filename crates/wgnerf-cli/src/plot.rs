//! The run folder's PSNR curve (`psnr.png`): drawn by plotters into a pixel buffer, its text
//! through ab_glyph with a font a crate ships, so no system font is needed.

use plotters::prelude::*;
use plotters::style::FontStyle;
use wgnerf::picture::Rgb;
use wgnerf::{Error, Result};

const TRAIN_COLOR: RGBColor = RGBColor(40, 110, 220);
const VAL_COLOR: RGBColor = RGBColor(230, 90, 30);
const FONT: &str = "sans-serif";

/// The plot's font (Ubuntu Light, shipped by `epaint_default_fonts`), registered once.
fn register_font() -> Result<()> {
    static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, epaint_default_fonts::UBUNTU_LIGHT).is_ok()
    });
    ok.then_some(()).ok_or_else(|| Error::config("the plot font does not load"))
}

/// The PSNR curve: train (blue) and validation (orange, with dots) against step; points that
/// are not finite are left out.
pub fn psnr_plot(train: &[(u32, f64)], val: &[(u32, f64)]) -> Result<Rgb> {
    register_font()?;
    let (w, h) = (720u32, 420u32);
    let finite = |s: &[(u32, f64)]| {
        s.iter().filter(|p| p.1.is_finite()).map(|&(x, y)| (x as f64, y)).collect::<Vec<_>>()
    };
    let (train, val) = (finite(train), finite(val));
    let all = || train.iter().chain(&val);
    let max_step = all().map(|p| p.0).fold(1.0, f64::max);
    let (lo, hi) = all().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let (lo, hi) = if lo.is_finite() { ((lo - 1.0).floor(), (hi + 1.0).ceil()) } else { (0.0, 30.0) };
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let plot_error = |e: &dyn std::fmt::Display| Error::config(format!("drawing the PSNR plot: {e}"));
        root.fill(&WHITE).map_err(|e| plot_error(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .caption("PSNR (dB)", (FONT, 20))
            .build_cartesian_2d(0.0..max_step, lo..hi)
            .map_err(|e| plot_error(&e))?;
        chart
            .configure_mesh()
            .x_desc("step")
            .y_desc("dB")
            .label_style((FONT, 14))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| plot_error(&e))?;
        chart
            .draw_series(LineSeries::new(train.iter().copied(), TRAIN_COLOR.stroke_width(2)))
            .map_err(|e| plot_error(&e))?
            .label("batch")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], TRAIN_COLOR.stroke_width(2)));
        chart
            .draw_series(LineSeries::new(val.iter().copied(), VAL_COLOR.stroke_width(2)))
            .map_err(|e| plot_error(&e))?
            .label("validation")
            .legend(|(x, y)| Circle::new((x + 9, y), 4, VAL_COLOR.filled()));
        chart
            .draw_series(val.iter().map(|&p| Circle::new(p, 4, VAL_COLOR.filled())))
            .map_err(|e| plot_error(&e))?;
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .label_font((FONT, 14))
            .background_style(WHITE.mix(0.8))
            .border_style(RGBColor(200, 200, 200))
            .draw()
            .map_err(|e| plot_error(&e))?;
        root.present().map_err(|e| plot_error(&e))?;
    }
    Rgb::from_raw(w, h, buf).ok_or_else(|| Error::config("the PSNR plot's buffer has the wrong size"))
}

#[cfg(test)]
mod tests {
    use super::psnr_plot;

    #[test]
    fn psnr_plot_draws_both_curves_with_text() {
        let train: Vec<(u32, f64)> = (0..50).map(|s| (s * 10, 10.0 + s as f64 * 0.3)).collect();
        let val = [(100, 14.0), (300, f64::NAN), (490, 22.0)];
        let img = psnr_plot(&train, &val).unwrap();
        assert_eq!((img.width(), img.height()), (720, 420));
        let count = |c: [u8; 3]| img.pixels().filter(|p| p.0 == c).count();
        assert!(count([40, 110, 220]) > 100, "the train curve");
        assert!(count([230, 90, 30]) > 50, "the validation points");
        // Text is anti-aliased grey-to-black: some dark pixels that are neither curve.
        assert!(img.pixels().filter(|p| p.0.iter().all(|&v| v < 100)).count() > 200, "labels");
        let empty = psnr_plot(&[], &[]).unwrap();
        assert_eq!(empty.width(), 720);
    }
}
