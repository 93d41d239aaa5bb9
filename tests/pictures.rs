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
        depth: (0..n).map(|_| f(2.0, 6.0)).collect(),
    }
}

#[test]
fn exr_holds_colour_opacity_and_depth_exactly() {
    let view = random_view(7, 5);
    let path = scratch!("exr").join("view.exr");
    picture::save_exr(&view, &path).unwrap();
    let image = exr::prelude::read_first_flat_layer_from_file(&path).unwrap();
    let layer = &image.layer_data;
    assert_eq!((layer.size.x(), layer.size.y()), (7, 5));
    let channel = |name: &str| -> Vec<f32> {
        let c = layer.channel_data.list.iter().find(|c| c.name == *name).unwrap_or_else(|| panic!("{name}"));
        match &c.sample_data {
            exr::prelude::FlatSamples::F32(v) => v.clone(),
            other => panic!("{name} is not f32: {other:?}"),
        }
    };
    for (k, name) in ["R", "G", "B"].iter().enumerate() {
        assert_eq!(channel(name), view.rgb.iter().map(|c| c[k]).collect::<Vec<_>>(), "{name}");
    }
    assert_eq!(channel("A"), view.opacity);
    assert_eq!(channel("Z"), view.depth);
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
