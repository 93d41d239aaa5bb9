//! Pictures people look at: rendered views, depth maps and side-by-side comparisons, as PNG files (and raw 16-bit depth); and rendered views in full float as OpenEXR for other tools.

use std::path::Path;

use crate::dataset::Image;
use crate::error::{Error, Result};

/// What a render produces, row-major, one value per pixel.
#[derive(Clone, Debug)]
pub struct RenderedView {
    /// Pixels across.
    pub width: u32,
    /// Pixels down.
    pub height: u32,
    /// Colour on the background, linear [0, 1] (unclipped).
    pub rgb: Vec<[f32; 3]>,
    /// Accumulated opacity.
    pub opacity: Vec<f32>,
    /// The grey level the colour is composited on (scores put the ground truth on it too).
    pub background: f32,
    /// Expected z-depth, `sum_i w_i t_i` (0 where the ray is empty).
    pub depth: Vec<f32>,
}

impl RenderedView {
    /// Refuses a view whose colour, opacity or depth is not one value per pixel (its fields
    /// are public, so an app may have changed them).
    pub fn check(&self) -> Result<()> {
        let n = self.width as u64 * self.height as u64;
        let lens = [self.rgb.len(), self.opacity.len(), self.depth.len()];
        if lens.iter().any(|&l| l as u64 != n) {
            return Err(Error::config(format!(
                "a {}x{} rendered view holds {} colours, {} opacities and {} depths, not {n} of each",
                self.width, self.height, lens[0], lens[1], lens[2]
            )));
        }
        Ok(())
    }
}

/// An 8-bit RGB picture.
pub type Rgb = image::RgbImage;

fn to_u8(x: f32) -> u8 {
    (x.clamp(0.0, 1.0) * 255.0 + 0.5) as u8
}

/// The render's colour, clamped to [0, 1] and rounded to 8 bits.
pub fn rgb_image(view: &RenderedView) -> Result<Rgb> {
    view.check()?;
    Ok(Rgb::from_fn(view.width, view.height, |x, y| {
        let c = view.rgb[(y * view.width + x) as usize];
        image::Rgb([to_u8(c[0]), to_u8(c[1]), to_u8(c[2])])
    }))
}

/// Opacity below which a pixel's ray hit nothing: no depth.
pub const EMPTY: f32 = 1e-3;

/// The depth of what a pixel's ray hit (`sum w_i t_i / A`), None where it hit nothing.
fn hit_depth(view: &RenderedView, i: usize) -> Option<f32> {
    let a = view.opacity[i];
    (a >= EMPTY).then(|| view.depth[i] / a)
}

/// Depth between `near` and `far` through the turbo colour map (blue near, red far), faded
/// by opacity; empty space black.
pub fn depth_image(view: &RenderedView, near: f32, far: f32) -> Result<Rgb> {
    view.check()?;
    Ok(Rgb::from_fn(view.width, view.height, |x, y| {
        let i = (y * view.width + x) as usize;
        let Some(z) = hit_depth(view, i) else { return image::Rgb([0, 0, 0]) };
        let t = ((z - near) / (far - near)).clamp(0.0, 1.0);
        let c = colorous::TURBO.eval_continuous(if t.is_nan() { 0.0 } else { t as f64 });
        let a = view.opacity[i].clamp(0.0, 1.0);
        image::Rgb([c.r, c.g, c.b].map(|v| (v as f32 * a + 0.5) as u8))
    }))
}

/// Raw depth as 16-bit grey: 0 where the ray hit nothing, else `1 + round(65534 (z - near) /
/// (far - near))` (clipped to the range), so `z = near + (v - 1) (far - near) / 65534`.
pub fn depth16_image(
    view: &RenderedView,
    near: f32,
    far: f32,
) -> Result<image::ImageBuffer<image::Luma<u16>, Vec<u16>>> {
    view.check()?;
    Ok(image::ImageBuffer::from_fn(view.width, view.height, |x, y| {
        let i = (y * view.width + x) as usize;
        let v = hit_depth(view, i).map_or(0, |z| {
            let t = ((z - near) as f64 / (far - near) as f64).clamp(0.0, 1.0);
            1 + (if t.is_nan() { 0.0 } else { t } * 65534.0).round() as u16
        });
        image::Luma([v])
    }))
}

/// Mean absolute error over RGB at which the error panel saturates.
pub const ERROR_SCALE: f64 = 0.25;

/// Ground truth | prediction | error (mean absolute RGB error through inferno, black 0 to
/// yellow at `ERROR_SCALE` and above), for a prediction at the ground truth's size.
pub fn compare_image(view: &RenderedView, truth: &Image) -> Result<Rgb> {
    if (view.width, view.height) != (truth.width, truth.height) {
        return Err(Error::config(format!(
            "cannot compare a {}x{} render with {}x{} ground truth",
            view.width, view.height, truth.width, truth.height
        )));
    }
    let truth_picture = target_image(truth, view.background)?;
    let prediction = rgb_image(view)?;
    let target = truth.on_background(view.background);
    let error = Rgb::from_fn(view.width, view.height, |x, y| {
        let i = (y * view.width + x) as usize;
        let p = view.rgb[i];
        let e = (0..3).map(|c| (p[c].clamp(0.0, 1.0) as f64 - target[i][c]).abs()).sum::<f64>() / 3.0;
        // A non-finite prediction shows at full error.
        let t = if e.is_nan() { 1.0 } else { (e / ERROR_SCALE).min(1.0) };
        let c = colorous::INFERNO.eval_continuous(t);
        image::Rgb([c.r, c.g, c.b])
    });
    Ok(side_by_side(&[&truth_picture, &prediction, &error]))
}

/// A ground-truth image over the grey level `background`.
pub fn target_image(img: &Image, background: f32) -> Result<Rgb> {
    img.check_bytes()?;
    let px = img.on_background(background);
    Ok(Rgb::from_fn(img.width, img.height, |x, y| {
        let c = px[(y * img.width + x) as usize];
        image::Rgb(c.map(|v| to_u8(v as f32)))
    }))
}

/// Images side by side with a 2-pixel white gap.
pub fn side_by_side(images: &[&Rgb]) -> Rgb {
    let h = images.iter().map(|i| i.height()).max().unwrap_or(0);
    let w = images.iter().map(|i| i.width()).sum::<u32>() + 2 * images.len().saturating_sub(1) as u32;
    let mut out = Rgb::from_pixel(w, h, image::Rgb([255, 255, 255]));
    let mut x0 = 0;
    for img in images {
        image::imageops::replace(&mut out, *img, x0 as i64, 0);
        x0 += img.width() + 2;
    }
    out
}

/// Enlarged by a whole factor (nearest neighbour) until at least `min_height` pixels high,
/// so small views stay legible.
pub fn enlarge(img: &Rgb, min_height: u32) -> Rgb {
    let f = min_height.div_ceil(img.height().max(1)).max(1);
    if f == 1 {
        return img.clone();
    }
    image::imageops::resize(img, img.width() * f, img.height() * f, image::imageops::FilterType::Nearest)
}

/// Without the `exr` feature: OpenEXR output is refused with an error saying so.
#[cfg(not(feature = "exr"))]
pub fn save_exr(_view: &RenderedView, path: &Path) -> Result<()> {
    Err(Error::bad_file(path, "OpenEXR output needs wgnerf built with its `exr` feature"))
}

/// Writes `view` as a 32-bit float OpenEXR file for compositing tools: R, G, B linear and
/// premultiplied (the colour over black: the view's background taken back out), A the accumulated
/// opacity, Z the depth of what the ray hit (`sum w_i t_i / A`; 0 where A < 1e-3). Needs the
/// `exr` feature (on by default); without it this returns an error.
#[cfg(feature = "exr")]
pub fn save_exr(view: &RenderedView, path: &Path) -> Result<()> {
    use exr::prelude::{Image, SpecificChannels, WritableImage};
    view.check()?;
    let w = view.width as usize;
    let pixels = SpecificChannels::build()
        .with_channel("R")
        .with_channel("G")
        .with_channel("B")
        .with_channel("A")
        .with_channel("Z")
        .with_pixel_fn(|p| {
            let i = p.y() * w + p.x();
            let a = view.opacity[i];
            let c = view.rgb[i].map(|v| v - (1.0 - a) * view.background);
            let z = if a < 1e-3 { 0.0 } else { view.depth[i] / a };
            (c[0], c[1], c[2], a, z)
        });
    Image::from_channels((w, view.height as usize), pixels)
        .write()
        .to_file(path)
        .map_err(|e| Error::bad_file(path, format!("cannot write OpenEXR: {e}")))
}

/// Saves `img` in the format its extension names (`.png`, `.jpg`, ...).
pub fn save<P>(img: &image::ImageBuffer<P, Vec<P::Subpixel>>, path: &Path) -> Result<()>
where
    P: image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
{
    img.save(path).map_err(|e| Error::bad_file(path, format!("could not write the image: {e}")))
}
