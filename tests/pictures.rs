//! Rendered views written as files read back as what was rendered. Needs no GPU.

use wgnerf::picture;
use wgnerf::renderer::RenderedView;
use wgnerf_tests::{rng, scratch};

fn random_view(w: u32, h: u32) -> RenderedView {
    let mut r = rng("pictures");
    let n = (w * h) as usize;
    let mut f = |lo: f64, hi: f64| r.range(lo, hi) as f32;
    RenderedView {
        width: w,
        height: h,
        rgb: (0..n).map(|_| [f(-0.1, 1.1), f(-0.1, 1.1), f(-0.1, 1.1)]).collect(),
        opacity: (0..n).map(|_| f(0.0, 1.0)).collect(),
        depth: (0..n).map(|_| f(0.0, 6.0)).collect(),
    }
}

#[test]
fn exr_holds_premultiplied_colour_opacity_and_depth() {
    let view = random_view(7, 5);
    let background = 0.8;
    let path = scratch!("exr").join("view.exr");
    picture::save_exr(&view, background, &path).unwrap();
    let image = exr::prelude::read_first_flat_layer_from_file(&path).unwrap();
    let layer = &image.layer_data;
    assert_eq!((layer.size.x(), layer.size.y()), (7, 5));
    let channel = |name: &str| -> Vec<f64> {
        let c = layer.channel_data.list.iter().find(|c| c.name == *name).unwrap_or_else(|| panic!("{name}"));
        match &c.sample_data {
            exr::prelude::FlatSamples::F32(v) => v.iter().map(|&x| x as f64).collect(),
            other => panic!("{name} is not f32: {other:?}"),
        }
    };
    let a: Vec<f64> = view.opacity.iter().map(|&x| x as f64).collect();
    assert_eq!(channel("A"), a);
    for (k, name) in ["R", "G", "B"].iter().enumerate() {
        let got = channel(name);
        for i in 0..got.len() {
            // Over the background again, the premultiplied colour is what was rendered.
            let back = got[i] + (1.0 - a[i]) * background as f64;
            assert!((back - view.rgb[i][k] as f64).abs() < 1e-6, "{name}[{i}]: {back} vs {}", view.rgb[i][k]);
        }
    }
    let z = channel("Z");
    for i in 0..z.len() {
        let want = if a[i] < 1e-3 { 0.0 } else { view.depth[i] as f64 / a[i] };
        assert!((z[i] - want).abs() <= 1e-6 * want.abs().max(1.0), "Z[{i}]: {} vs {want}", z[i]);
    }
}

#[test]
fn png_is_the_clipped_colour() {
    let view = random_view(6, 4);
    let img = picture::rgb_image(&view);
    for (i, p) in img.pixels().enumerate() {
        for k in 0..3 {
            let want = (view.rgb[i][k].clamp(0.0, 1.0) * 255.0).round() as u8;
            assert_eq!(p.0[k], want, "pixel {i} channel {k}");
        }
    }
}
