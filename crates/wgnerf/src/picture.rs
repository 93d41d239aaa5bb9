//! Pictures people look at: rendered views, depth maps, side-by-side comparisons and the
//! PSNR curve, as PNG files; and rendered views in full float as OpenEXR for other tools.

use std::path::Path;

use crate::dataset::Image;
use crate::error::{Error, Result};
use crate::renderer::RenderedView;

pub type Rgb = image::RgbImage;

fn to_u8(x: f32) -> u8 {
    (x.clamp(0.0, 1.0) * 255.0 + 0.5) as u8
}

pub fn rgb_image(view: &RenderedView) -> Rgb {
    Rgb::from_fn(view.width, view.height, |x, y| {
        let c = view.rgb[(y * view.width + x) as usize];
        image::Rgb([to_u8(c[0]), to_u8(c[1]), to_u8(c[2])])
    })
}

/// Expected depth between `near` and `far` through a blue-to-yellow ramp; empty space black.
pub fn depth_image(view: &RenderedView, near: f32, far: f32) -> Rgb {
    Rgb::from_fn(view.width, view.height, |x, y| {
        let i = (y * view.width + x) as usize;
        let a = view.opacity[i];
        if a < 1e-3 {
            return image::Rgb([0, 0, 0]);
        }
        let z = ((view.depth[i] / a - near) / (far - near)).clamp(0.0, 1.0);
        let c = [0.15 + 0.8 * z, 0.1 + 0.75 * z.sqrt(), 0.6 * (1.0 - z) + 0.1];
        image::Rgb(c.map(|v| to_u8(v * a.min(1.0))))
    })
}

/// A ground-truth image over white.
pub fn target_image(img: &Image) -> Rgb {
    let px = img.on_white();
    Rgb::from_fn(img.width, img.height, |x, y| {
        let c = px[(y * img.width + x) as usize];
        image::Rgb(c.map(|v| to_u8(v as f32)))
    })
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

/// Writes `view` as a 32-bit float OpenEXR file for compositing tools: R, G, B linear and
/// premultiplied (the colour over black: `background` taken back out), A the accumulated
/// opacity, Z the depth of what the ray hit (`sum w_i t_i / A`; 0 where A < 1e-3).
pub fn save_exr(view: &RenderedView, background: f32, path: &Path) -> Result<()> {
    use exr::prelude::{Image, SpecificChannels, WritableImage};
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
            let c = view.rgb[i].map(|v| v - (1.0 - a) * background);
            let z = if a < 1e-3 { 0.0 } else { view.depth[i] / a };
            (c[0], c[1], c[2], a, z)
        });
    Image::from_channels((w, view.height as usize), pixels)
        .write()
        .to_file(path)
        .map_err(|e| Error::bad_file(path, format!("cannot write OpenEXR: {e}")))
}

pub fn save(img: &Rgb, path: &Path) -> Result<()> {
    img.save(path).map_err(|e| Error::bad_file(path, format!("could not write PNG: {e}")))
}

/// 3×5 glyphs for the plot's labels, one row of bits per line (MSB left).
fn glyph(c: char) -> [u8; 5] {
    match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 2, 2],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        'k' => [4, 5, 6, 5, 5],
        'A' => [2, 5, 7, 5, 5],
        'B' => [6, 5, 6, 5, 6],
        'D' => [6, 5, 5, 5, 6],
        'E' => [7, 4, 6, 4, 7],
        'I' => [7, 2, 2, 2, 7],
        'L' => [4, 4, 4, 4, 7],
        'N' => [5, 7, 7, 5, 5],
        'P' => [6, 5, 6, 4, 4],
        'R' => [6, 5, 6, 5, 5],
        'S' => [7, 4, 7, 1, 7],
        'T' => [7, 2, 2, 2, 2],
        'V' => [5, 5, 5, 5, 2],
        _ => [0; 5],
    }
}

fn text(img: &mut Rgb, x: i64, y: i64, s: &str, scale: i64, color: [u8; 3]) {
    for (i, c) in s.chars().enumerate() {
        let g = glyph(c);
        for (row, bits) in g.iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) != 0 {
                    for dy in 0..scale {
                        for dx in 0..scale {
                            put(
                                img,
                                x + (i as i64 * 4 + col) * scale + dx,
                                y + row as i64 * scale + dy,
                                color,
                            );
                        }
                    }
                }
            }
        }
    }
}

fn put(img: &mut Rgb, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, image::Rgb(c));
    }
}

fn line(img: &mut Rgb, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: [u8; 3]) {
    let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
    for i in 0..=n {
        let t = i as f64 / n as f64;
        let (x, y) = (x0 + (x1 - x0) * t, y0 + (y1 - y0) * t);
        for d in [(0, 0), (1, 0), (0, 1)] {
            put(img, x.round() as i64 + d.0, y.round() as i64 + d.1, c);
        }
    }
}

fn tick_label(v: f64) -> String {
    if v >= 10_000.0 {
        format!("{}k", (v / 1000.0).round())
    } else if v.fract() == 0.0 {
        format!("{v}")
    } else {
        format!("{v:.1}")
    }
}

/// A "nice" tick step covering `span` in about `n` steps.
fn nice_step(span: f64, n: f64) -> f64 {
    let raw = (span / n).max(1e-9);
    let mag = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * mag).find(|s| *s >= raw).unwrap_or(10.0 * mag)
}

const TRAIN_COLOR: [u8; 3] = [40, 110, 220];
const VAL_COLOR: [u8; 3] = [230, 90, 30];

/// The PSNR curve: train (blue) and validation (orange, with dots) against step.
pub fn psnr_plot(train: &[(u32, f64)], val: &[(u32, f64)]) -> Rgb {
    let (w, h) = (720u32, 420u32);
    let (left, right, top, bottom) = (60.0, 20.0, 30.0, 40.0);
    let mut img = Rgb::from_pixel(w, h, image::Rgb([255, 255, 255]));
    let all: Vec<&(u32, f64)> = train.iter().chain(val).filter(|p| p.1.is_finite()).collect();
    let max_step = all.iter().map(|p| p.0).max().unwrap_or(1).max(1) as f64;
    let (mut lo, mut hi) =
        all.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
    if !lo.is_finite() {
        (lo, hi) = (0.0, 30.0);
    }
    let ystep = nice_step((hi - lo).max(1.0), 6.0);
    let (lo, hi) = ((lo / ystep).floor() * ystep, ((hi / ystep).ceil() * ystep).max(lo + ystep));
    let xs = |s: f64| left + (w as f64 - left - right) * s / max_step;
    let ys = |v: f64| top + (h as f64 - top - bottom) * (1.0 - (v - lo) / (hi - lo));
    let grid = [225, 225, 225];
    let ink = [60, 60, 60];
    let mut v = lo;
    while v <= hi + 1e-9 {
        line(&mut img, (left, ys(v)), (w as f64 - right, ys(v)), grid);
        text(&mut img, 8, ys(v) as i64 - 5, &tick_label(v), 2, ink);
        v += ystep;
    }
    let xstep = nice_step(max_step, 6.0);
    let mut s = 0.0;
    while s <= max_step + 1e-9 {
        line(&mut img, (xs(s), top), (xs(s), h as f64 - bottom), grid);
        text(&mut img, xs(s) as i64 - 8, h as i64 - bottom as i64 + 8, &tick_label(s), 2, ink);
        s += xstep;
    }
    line(&mut img, (left, top), (left, h as f64 - bottom), ink);
    line(&mut img, (left, h as f64 - bottom), (w as f64 - right, h as f64 - bottom), ink);
    for (series, color) in [(train, TRAIN_COLOR), (val, VAL_COLOR)] {
        for pair in series.windows(2) {
            let ends = [pair[0], pair[1]].map(|(step, db)| (xs(step as f64), ys(db)));
            line(&mut img, ends[0], ends[1], color);
        }
    }
    for p in val {
        for dy in -3..=3 {
            for dx in -3..=3 {
                put(&mut img, xs(p.0 as f64) as i64 + dx, ys(p.1) as i64 + dy, VAL_COLOR);
            }
        }
    }
    text(&mut img, 8, 6, "PSNR DB", 2, ink);
    text(&mut img, w as i64 - 70, h as i64 - 16, "STEP", 2, ink);
    text(&mut img, 200, 6, "TRAIN", 2, TRAIN_COLOR);
    text(&mut img, 270, 6, "VAL", 2, VAL_COLOR);
    img
}
