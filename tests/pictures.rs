//! Rendered views written as files read back as what was rendered. Needs no GPU.

use wgnerf::picture;
use wgnerf::picture::RenderedView;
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
        background: 0.8,
    }
}

#[test]
fn exr_holds_premultiplied_colour_opacity_and_depth() {
    let view = random_view(7, 5);
    let background = view.background;
    let path = scratch!("exr").join("view.exr");
    picture::save_exr(&view, &path).unwrap();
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
    let img = picture::rgb_image(&view).unwrap();
    for (i, p) in img.pixels().enumerate() {
        for k in 0..3 {
            let want = (view.rgb[i][k].clamp(0.0, 1.0) * 255.0).round() as u8;
            assert_eq!(p.0[k], want, "pixel {i} channel {k}");
        }
    }
}

#[test]
fn depth16_holds_the_depth_in_its_range() {
    let view = random_view(9, 5);
    let (near, far) = (1.0f32, 5.0f32);
    let img = picture::depth16_image(&view, near, far).unwrap();
    let path = scratch!("depth16").join("d.png");
    picture::save(&img, &path).unwrap();
    let back = image::open(&path).unwrap().into_luma16();
    assert_eq!(back, img, "16 bits survive the PNG");
    for (i, p) in back.pixels().enumerate() {
        let a = view.opacity[i];
        if a < 1e-3 {
            assert_eq!(p.0[0], 0, "pixel {i}: empty");
            continue;
        }
        let z = (view.depth[i] / a).clamp(near, far);
        let decoded = near + (p.0[0] as f32 - 1.0) * (far - near) / 65534.0;
        assert!(p.0[0] >= 1 && (decoded - z).abs() <= (far - near) / 65534.0, "pixel {i}: {decoded} vs {z}");
    }
}

#[test]
fn depth_uses_turbo_and_empty_is_black() {
    let mut view = random_view(4, 1);
    view.opacity = vec![1.0, 1.0, 0.0, 1.0];
    view.depth = vec![2.0, 6.0, 0.0, 4.0];
    let img = picture::depth_image(&view, 2.0, 6.0).unwrap();
    let turbo = |t: f64| {
        let c = colorous::TURBO.eval_continuous(t);
        [c.r, c.g, c.b]
    };
    assert_eq!(img.get_pixel(0, 0).0, turbo(0.0));
    assert_eq!(img.get_pixel(1, 0).0, turbo(1.0));
    assert_eq!(img.get_pixel(2, 0).0, [0, 0, 0]);
    assert_eq!(img.get_pixel(3, 0).0, turbo(0.5));
}

#[test]
fn compare_shows_truth_prediction_and_error() {
    let view = random_view(6, 4);
    let truth = wgnerf::dataset::Image { width: 6, height: 4, rgba: vec![255; 6 * 4 * 4] };
    let img = picture::compare_image(&view, &truth).unwrap();
    assert_eq!((img.width(), img.height()), (3 * 6 + 2 * 2, 4));
    assert_eq!(img.get_pixel(0, 0).0, [255; 3], "white ground truth first");
    assert_eq!(
        *img.get_pixel(8, 1),
        *picture::rgb_image(&view).unwrap().get_pixel(0, 1),
        "then the prediction"
    );
    let small = wgnerf::dataset::Image { width: 3, height: 4, rgba: vec![255; 3 * 4 * 4] };
    assert!(picture::compare_image(&view, &small).unwrap_err().to_string().contains("6x4"));
}

/// A view whose colour, opacity or depth is not one value a pixel is refused by every picture,
/// not read past its end.
#[test]
fn pictures_of_inconsistent_views_are_refused() {
    let good = random_view(6, 4);
    let cut = |f: &dyn Fn(&mut RenderedView)| {
        let mut v = good.clone();
        f(&mut v);
        v
    };
    for bad in [cut(&|v| v.rgb.truncate(5)), cut(&|v| v.opacity.truncate(23)), cut(&|v| v.depth.clear())] {
        assert!(says(picture::rgb_image(&bad)).contains("rendered view holds"));
        assert!(says(picture::depth_image(&bad, 2.0, 6.0)).contains("rendered view holds"));
        assert!(says(picture::depth16_image(&bad, 2.0, 6.0)).contains("rendered view holds"));
        let path = scratch!("inconsistent").join("v.exr");
        assert!(says(picture::save_exr(&bad, &path)).contains("rendered view holds"));
    }
    let truth = wgnerf::dataset::Image { width: 6, height: 4, rgba: vec![0; 10] };
    assert!(says(picture::target_image(&truth, 1.0)).contains("holds 10 bytes"));
    assert!(picture::compare_image(&good, &truth).is_err());
}

fn says<T>(result: wgnerf::Result<T>) -> String {
    result.map(|_| ()).unwrap_err().to_string()
}
