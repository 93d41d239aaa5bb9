//! Bad datasets are refused with an error naming the file and the problem. Needs no GPU.

use std::path::{Path, PathBuf};

use glam::DVec3;
use wgnerf::camera::Camera;
use wgnerf::dataset::undistort::Distortion;
use wgnerf::dataset::{load, load_with, Dataset, Format, LoadOptions};
use wgnerf_tests::scratch;

#[path = "dataset_fixtures.rs"]
mod fixtures;

const POSE: &str = "1 0 0 0\n0 -1 0 0\n0 0 -1 4\n0 0 0 1\n";

fn png(path: &Path, w: u32, h: u32) {
    image::RgbaImage::from_pixel(w, h, image::Rgba([200, 100, 50, 255])).save(path).unwrap();
}

/// A valid NSVF dataset of 4x3 images: two training views, one validation view, one test pose.
fn nsvf(name: &str) -> PathBuf {
    let d = scratch!(name);
    std::fs::create_dir_all(d.join("pose")).unwrap();
    std::fs::create_dir_all(d.join("rgb")).unwrap();
    std::fs::write(d.join("intrinsics.txt"), "5.0 2.0 1.5 0.\n0. 0. 0.\n0.\n1.\n4 3\n").unwrap();
    for n in ["0_train_0000", "0_train_0001", "1_val_0000"] {
        std::fs::write(d.join("pose").join(format!("{n}.txt")), POSE).unwrap();
        png(&d.join("rgb").join(format!("{n}.png")), 4, 3);
    }
    std::fs::write(d.join("pose/2_test_0000.txt"), POSE).unwrap();
    d
}

fn blender(name: &str) -> PathBuf {
    let d = scratch!(name);
    std::fs::create_dir_all(d.join("train")).unwrap();
    png(&d.join("train/r_0.png"), 4, 3);
    png(&d.join("train/r_1.png"), 4, 3);
    write_transforms(
        &d,
        "transforms_train.json",
        r#"{"camera_angle_x": 0.69, "frames": [
        {"file_path": "./train/r_0", "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]},
        {"file_path": "./train/r_1", "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]}]}"#,
    );
    d
}

fn write_transforms(d: &Path, name: &str, text: &str) {
    std::fs::write(d.join(name), text).unwrap();
}

/// The dataset at `d` is refused with a message naming `file` and containing `problem`.
fn refused(d: &Path, format: Option<Format>, file: &str, problem: &str) {
    let e = load(d, format).expect_err("must be refused").to_string();
    assert!(!e.contains('\n'), "error '{e}' spans lines");
    assert!(e.contains(file), "error '{e}' does not name '{file}'");
    assert!(e.to_lowercase().contains(&problem.to_lowercase()), "error '{e}' does not say '{problem}'");
}

#[test]
fn valid_datasets_load() {
    let ds = load(&nsvf("ok"), None).unwrap();
    assert_eq!((ds.train.len(), ds.val.len(), ds.test.len()), (2, 1, 1));
    assert!(ds.test[0].image.is_none(), "test poses need no image");
    assert_eq!(ds.train[0].name, "0_train_0000");
    let ds = load(&blender("ok-blender"), None).unwrap();
    assert_eq!(ds.train.len(), 2);
    assert_eq!(ds.train[1].name, "r_1");
    // OpenGL axes become OpenCV axes: the camera looks down -z of the world.
    let fwd = ds.train[0].camera.c2w.transform_vector3(glam::DVec3::Z);
    assert!((fwd.z + 1.0).abs() < 1e-9, "{fwd}");
}

/// A load tells how far its decoding has got: each image once, never more than listed, up to
/// all of them; fitted to a budget (the cameras read first, without their images) the same.
#[test]
fn loading_tells_its_progress() {
    use std::sync::{Arc, Mutex};
    let d = nsvf("progress");
    for fit in
        [None, Some(wgnerf::dataset::ImageBudget { bytes: 1 << 30, max_side: 1 << 14, max_images: 64 })]
    {
        let seen = Arc::new(Mutex::new(Vec::new()));
        let log = seen.clone();
        let mut opts = LoadOptions::default();
        opts.fit = fit;
        opts.progress = Some(wgnerf::LoadProgress(Arc::new(move |done, listed| {
            log.lock().unwrap().push((done, listed))
        })));
        let ds = load_with(&d, None, &opts).unwrap();
        let with_image = all_views(&ds).iter().filter(|v| v.image.is_some()).count();
        assert_eq!(with_image, 3);
        // Listed (nothing decoded yet), then one report per decoded image, from any worker.
        let mut reports = seen.lock().unwrap().clone();
        reports.sort();
        assert_eq!(reports, [(0, 3), (1, 3), (2, 3), (3, 3)], "fit {fit:?}");
    }
}

#[test]
fn missing_image() {
    let d = nsvf("missing-image");
    std::fs::remove_file(d.join("rgb/0_train_0001.png")).unwrap();
    refused(&d, None, "0_train_0001.png", "missing image");
}

/// Two pose files of one stem (extensions differing in case) or two images of one pose are
/// refused, naming both, rather than loaded as two views or one picked by directory order.
#[test]
fn nsvf_views_of_one_name_are_refused() {
    let d = nsvf("twice-posed");
    std::fs::write(d.join("pose/0_train_0000.TXT"), POSE).unwrap();
    refused(&d, None, "0_train_0000", "two views of the same name");
    let d = nsvf("twice-imaged");
    png(&d.join("rgb/0_train_0001.bmp"), 4, 3);
    refused(&d, None, "0_train_0001.", "are both images of pose 0_train_0001");
}

#[test]
fn corrupt_image() {
    let d = nsvf("corrupt-image");
    std::fs::write(d.join("rgb/0_train_0000.png"), b"\x89PNG\r\n\x1a\nnot really").unwrap();
    refused(&d, None, "0_train_0000.png", "not a readable image");
}

/// A JPEG (here named .png) loads; cut short, it is refused (the decoder would fill the rest
/// with grey); one whose header declares 8000x8000 pixels in a few hundred bytes is refused
/// before anything is allocated for its pixels.
#[test]
fn truncated_and_bomb_jpegs_are_refused() {
    let d = nsvf("jpeg");
    std::fs::write(d.join("intrinsics.txt"), "50.0 32.0 24.0 0.\n64 48\n").unwrap();
    let mut r = wgnerf_tests::rng("jpeg");
    let mut jpeg = Vec::new();
    image::RgbImage::from_fn(64, 48, |_, _| image::Rgb([0, 1, 2].map(|_| (r.next_u64() % 256) as u8)))
        .write_to(&mut std::io::Cursor::new(&mut jpeg), image::ImageFormat::Jpeg)
        .unwrap();
    for n in ["0_train_0000", "0_train_0001", "1_val_0000"] {
        std::fs::write(d.join(format!("rgb/{n}.png")), &jpeg).unwrap();
    }
    load(&d, None).expect("a JPEG named .png is read by its content");
    let file = d.join("rgb/0_train_0000.png");
    std::fs::write(&file, &jpeg[..jpeg.len() - 200]).unwrap();
    refused(&d, None, "0_train_0000.png", "truncated");
    let sof = jpeg.windows(2).position(|w| w == [0xFF, 0xC0]).expect("a baseline JPEG's frame header");
    let mut bomb = jpeg.clone();
    bomb[sof + 5..sof + 9].copy_from_slice(&[0x1F, 0x40, 0x1F, 0x40]);
    let big = d.join("bomb.jpg");
    std::fs::write(&big, &bomb).unwrap();
    let e = wgnerf::dataset::read_image(&big, None).expect_err("a bomb").to_string();
    assert!(e.contains("bomb.jpg") && e.contains("8000x8000 pixels in"), "{e}");
}

#[test]
fn image_size_disagrees_with_intrinsics() {
    let d = nsvf("wrong-size");
    png(&d.join("rgb/1_val_0000.png"), 5, 3);
    refused(&d, None, "1_val_0000.png", "image is 5x3, the camera is 4x3");
}

#[test]
fn pose_not_4x4() {
    let d = nsvf("pose-3x4");
    std::fs::write(d.join("pose/0_train_0000.txt"), "1 0 0 0\n0 1 0 0\n0 0 1 4\n").unwrap();
    refused(&d, None, "0_train_0000.txt", "4x4");
}

#[test]
fn pose_with_nan_or_inf() {
    for (name, bad) in [("nan", "nan"), ("inf", "inf")] {
        let d = nsvf(&format!("pose-{name}"));
        std::fs::write(d.join("pose/0_train_0001.txt"), POSE.replacen("4", bad, 1)).unwrap();
        refused(&d, None, "0_train_0001.txt", "NaN or infinity");
    }
}

#[test]
fn pose_not_numbers() {
    let d = nsvf("pose-text");
    std::fs::write(d.join("pose/0_train_0000.txt"), "one two three").unwrap();
    refused(&d, None, "0_train_0000.txt", "not a number");
}

#[test]
fn missing_intrinsics() {
    let d = nsvf("no-intrinsics");
    std::fs::remove_file(d.join("intrinsics.txt")).unwrap();
    refused(&d, None, "intrinsics.txt", "no such file");
}

#[test]
fn malformed_intrinsics() {
    let d = nsvf("bad-intrinsics");
    std::fs::write(d.join("intrinsics.txt"), "5.0\n").unwrap();
    refused(&d, None, "intrinsics.txt", "expected a first line");
    std::fs::write(d.join("intrinsics.txt"), "5.0 2.0 1.5 0.\nfour three\n").unwrap();
    refused(&d, None, "intrinsics.txt", "not a number");
}

#[test]
fn zero_focal_length() {
    let d = nsvf("zero-focal");
    std::fs::write(d.join("intrinsics.txt"), "0.0 2.0 1.5 0.\n4 3\n").unwrap();
    refused(&d, None, "intrinsics.txt", "focal length must be positive");
    let d = blender("zero-angle");
    write_transforms(
        &d,
        "transforms_train.json",
        r#"{"camera_angle_x": 0.0, "frames": [
        {"file_path": "./train/r_0", "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]}]}"#,
    );
    refused(&d, None, "transforms_train.json", "camera_angle_x 0");
}

/// A folder without training views loads (a split can be rendered from it); training refuses
/// it, naming the folder. A folder without any view is refused at load.
#[test]
fn empty_training_split() {
    let d = nsvf("no-train");
    for n in ["0_train_0000", "0_train_0001"] {
        std::fs::remove_file(d.join(format!("pose/{n}.txt"))).unwrap();
        std::fs::remove_file(d.join(format!("rgb/{n}.png"))).unwrap();
    }
    let ds = load(&d, None).unwrap();
    assert_eq!((ds.train.len(), ds.val.len(), ds.test.len()), (0, 1, 1));
    let e = ds.require_training().expect_err("no training views").to_string();
    assert!(e.contains("no-train") && e.contains("training split is empty"), "{e}");
    for n in ["1_val_0000", "2_test_0000"] {
        std::fs::remove_file(d.join(format!("pose/{n}.txt"))).unwrap();
    }
    std::fs::remove_file(d.join("rgb/1_val_0000.png")).unwrap();
    refused(&d, None, "pose", "no pose files");
}

/// The NeRF-synthetic layout exactly as the original ships it: frames named r_0, r_1, ... in
/// train, val and test alike, file paths without extension, and test/ holding
/// r_N_depth_0000.png (and normal maps) beside r_N.png. A Blender folder with only a val
/// split loads too (to render it).
#[test]
fn blender_layout_as_the_original() {
    let d = scratch!("blender-original");
    let frame = |split: &str, i: u32| {
        format!(
            r#"{{"file_path": "./{split}/r_{i}", "rotation": 0.012, "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,{}],[0,0,0,1]]}}"#,
            4 + i
        )
    };
    for (split, n) in [("train", 3), ("val", 2), ("test", 2)] {
        std::fs::create_dir_all(d.join(split)).unwrap();
        let frames: Vec<String> = (0..n).map(|i| frame(split, i)).collect();
        write_transforms(
            &d,
            &format!("transforms_{split}.json"),
            &format!(r#"{{"camera_angle_x": 0.6911112070083618, "frames": [{}]}}"#, frames.join(",")),
        );
        for i in 0..n {
            png(&d.join(format!("{split}/r_{i}.png")), 4, 3);
            if split == "test" {
                png(&d.join(format!("test/r_{i}_depth_0000.png")), 4, 3);
                png(&d.join(format!("test/r_{i}_normal_0000.png")), 4, 3);
            }
        }
    }
    let ds = load(&d, None).unwrap();
    assert_eq!((ds.train.len(), ds.val.len(), ds.test.len()), (3, 2, 2));
    for views in [&ds.train, &ds.val, &ds.test] {
        let names: Vec<&str> = views.iter().map(|v| v.name.as_str()).collect();
        assert_eq!(names[..2], ["r_0", "r_1"]);
        assert!(views.iter().all(|v| v.image.is_some()));
    }
    // Within a split a name is still unique.
    let dup = format!(r#"{{"camera_angle_x": 0.69, "frames": [{}, {}]}}"#, frame("val", 0), frame("val", 0));
    write_transforms(&d, "transforms_val.json", &dup);
    refused(&d, None, "transforms_val.json", "same name 'r_0'");
    // Only a val split: loads, with no training views.
    for f in ["transforms_train.json", "transforms_test.json"] {
        std::fs::remove_file(d.join(f)).unwrap();
    }
    write_transforms(
        &d,
        "transforms_val.json",
        &format!(r#"{{"camera_angle_x": 0.69, "frames": [{}]}}"#, frame("val", 1)),
    );
    let ds = load(&d, None).unwrap();
    assert_eq!((ds.train.len(), ds.val.len()), (0, 1));
}

/// Camera matrices must be rigid: last row 0 0 0 1, rotation part orthonormal (a nearly
/// orthonormal one, as exports round it, is made exactly so), no reflection.
#[test]
fn poses_must_be_rigid() {
    let d = nsvf("projective");
    let pose = d.join("pose/0_train_0001.txt");
    std::fs::write(&pose, "1 0 0 0\n0 -1 0 0\n0 0 -1 4\n5 5 5 1\n").unwrap();
    refused(&d, None, "0_train_0001.txt", "not 0 0 0 1");
    std::fs::write(&pose, "2 0 0 0\n0 -2 0 0\n0 0 -2 4\n0 0 0 1\n").unwrap();
    refused(&d, None, "0_train_0001.txt", "not orthonormal");
    std::fs::write(&pose, "-1 0 0 0\n0 -1 0 0\n0 0 -1 4\n0 0 0 1\n").unwrap();
    refused(&d, None, "0_train_0001.txt", "reflection");
    // Rounded to 4 digits: taken, and orthonormal to f64 rounding.
    let c = (0.3f64).cos();
    let s = (0.3f64).sin();
    std::fs::write(&pose, format!("{c:.4} {:.4} 0 0\n{s:.4} {c:.4} 0 0\n0 0 1 4\n0 0 0 1\n", -s)).unwrap();
    let ds = load(&d, None).unwrap();
    let v = ds.train.iter().find(|v| v.name == "0_train_0001").unwrap();
    let r = glam::DMat3::from_mat4(v.camera.c2w);
    let off = (r.transpose() * r - glam::DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .fold(0.0f64, |a, x| a.max(x.abs()));
    assert!(off < 1e-12, "not orthonormalised: {off:e}");
    assert!((r.x_axis.x - c).abs() < 1e-3 && v.camera.c2w.w_axis.z == 4.0);
}

#[test]
fn unknown_layout_and_missing_path() {
    let d = scratch!("unknown");
    std::fs::write(d.join("readme.txt"), "hello").unwrap();
    refused(&d, None, "unknown", "unknown layout");
    refused(&d.join("nowhere"), None, "nowhere", "no such file");
    // Forcing a layout that is not there names the file it needs.
    refused(&d, Some(Format::Blender), "transforms_train.json", "missing");
}

#[test]
fn blender_problems() {
    let d = blender("bad-json");
    write_transforms(&d, "transforms_train.json", "{\"camera_angle_x\": 0.7, \"frames\": [");
    refused(&d, None, "transforms_train.json", "malformed transforms file");

    let d = blender("no-angle");
    write_transforms(
        &d,
        "transforms_train.json",
        r#"{"frames": [
        {"file_path": "./train/r_0", "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]}]}"#,
    );
    refused(&d, None, "transforms_train.json", "missing camera_angle_x");

    let d = blender("not-4x4");
    write_transforms(
        &d,
        "transforms_train.json",
        r#"{"camera_angle_x": 0.7, "frames": [
        {"file_path": "./train/r_0", "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,4]]}]}"#,
    );
    refused(&d, None, "transforms_train.json", "not 4x4");

    let d = blender("blender-nan");
    write_transforms(
        &d,
        "transforms_train.json",
        r#"{"camera_angle_x": 0.7, "frames": [
        {"file_path": "./train/r_0", "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,1e999],[0,0,0,1]]}]}"#,
    );
    // serde reads 1e999 as infinity or refuses it: either way the file is named.
    let e = load(&d, None).expect_err("refused").to_string();
    assert!(e.contains("transforms_train.json"), "{e}");

    let d = blender("blender-missing-image");
    std::fs::remove_file(d.join("train/r_1.png")).unwrap();
    refused(&d, None, "r_1.png", "missing image");
}

/// Every view of `ds` in the order of the cameras they were written from (the number that
/// ends their name).
fn all_views(ds: &Dataset) -> Vec<&wgnerf::dataset::View> {
    let index = |name: &str| name.rsplit('_').next().and_then(|n| n.parse::<usize>().ok()).unwrap();
    let mut v: Vec<_> = ds.train.iter().chain(&ds.val).chain(&ds.test).collect();
    v.sort_by_key(|v| index(&v.name));
    v
}

fn assert_same_camera(a: &Camera, b: &Camera, what: &str) {
    // `all(... < 1e-9)` fails on NaN, which a max over the differences would drop.
    let pose = (a.c2w - b.c2w).to_cols_array();
    assert!(
        pose.iter().all(|v| v.abs() < 1e-9),
        "{what}: poses differ by {pose:?}\n{:?}\n{:?}",
        a.c2w,
        b.c2w
    );
    let d = [a.fx - b.fx, a.fy - b.fy, a.cx - b.cx, a.cy - b.cy];
    assert!(
        d.iter().all(|v| v.abs() < 1e-9) && (a.width, a.height) == (b.width, b.height),
        "{what}: intrinsics differ {a:?} {b:?}"
    );
}

#[test]
fn every_format_gives_back_the_cameras_it_was_written_from() {
    let cams = fixtures::cameras(5);
    let d = scratch!("fmt-nsvf");
    fixtures::nsvf(&d, &cams);
    let ds = load(&d, None).unwrap();
    assert_eq!((ds.train.len(), ds.val.len()), (4, 1));
    for (v, c) in all_views(&ds).iter().zip(&cams) {
        assert_same_camera(&v.camera, c, "nsvf");
    }
    let d = scratch!("fmt-blender");
    fixtures::blender(&d, &cams);
    let ds = load(&d, None).unwrap();
    assert_eq!(all_views(&ds).len(), cams.len(), "blender: views");
    for (v, c) in all_views(&ds).iter().zip(&cams) {
        assert!((v.camera.fx - c.fx).abs() < 1e-9);
        assert!((v.camera.c2w - c.c2w).to_cols_array().iter().all(|x| x.abs() < 1e-9));
    }
    assert_eq!(
        ds.train[0].image.as_ref().unwrap().rgba,
        fixtures::picture(0, fixtures::W, fixtures::H).into_raw()
    );

    // instant-ngp: JPEG, one file, every 2nd view held out, the aabb_scale 4 box.
    let d = scratch!("fmt-ngp");
    fixtures::ngp(&d, &cams, "");
    let ds = load_with(&d, None, &wgnerf_tests::with!(LoadOptions::default(), holdout_every = 2)).unwrap();
    assert_eq!((ds.train.len(), ds.val.len(), ds.test.len()), (2, 3, 0));
    assert_eq!(ds.val[0].name, "0000");
    for (v, c) in all_views(&ds).iter().zip(&cams) {
        assert_same_camera(&v.camera, c, "ngp");
    }
    let b = ds.scene_box.unwrap();
    let side = 4.0 / 0.33;
    assert!(b.lo.iter().chain(&b.hi).all(|v| (v.abs() - side / 2.0).abs() < 1e-9), "{b:?}");
    let img = ds.val[0].image.as_ref().unwrap();
    let want = fixtures::picture(0, fixtures::W, fixtures::H).into_raw();
    let err = img.rgba.iter().zip(&want).map(|(a, b)| (*a as f64 - *b as f64).abs()).sum::<f64>()
        / want.len() as f64;
    assert!(err < 20.0, "JPEG decodes to the picture (mean error {err})");
    assert!(ds.near > 0.0 && ds.far > ds.near && ds.bounds_from.contains("aabb_scale"), "{}", ds.bounds_from);
    // scale and offset move the box as instant-ngp's unit cube: p * scale + offset in [0.5 ± 2].
    fixtures::ngp(&d, &cams, r#", "scale": 0.5, "offset": [1.0, 0.5, 0.0]"#);
    let b = load(&d, None).unwrap().scene_box.unwrap();
    assert_eq!((b.lo, b.hi), ([-5.0, -4.0, -3.0], [3.0, 4.0, 5.0]));
    // A split from transforms_{train,val}.json where present.
    std::fs::copy(d.join("transforms.json"), d.join("transforms_train.json")).unwrap();
    let ds = load(&d, Some(Format::Ngp)).unwrap();
    assert_eq!((ds.train.len(), ds.val.len()), (5, 0));
}

#[test]
fn colmap_text_and_binary_give_the_same_dataset() {
    let cams = fixtures::cameras(6);
    let t = load(&fixtures::colmap_at(&scratch!("colmap-txt"), &cams, false), None).unwrap();
    let b = load(&fixtures::colmap_at(&scratch!("colmap-bin"), &cams, true), Some(Format::Colmap)).unwrap();
    assert_eq!((t.train.len(), t.val.len()), (5, 1));
    assert_eq!(t.scene_box, b.scene_box);
    assert_eq!((t.near, t.far), (b.near, b.far));
    let (tv, bv) = (all_views(&t), all_views(&b));
    assert_eq!(tv.len(), bv.len());
    // Normalised: the mean camera position is the origin, the cameras fill [-1, 1].
    let mean: DVec3 = cams.iter().map(|c| c.origin()).sum::<DVec3>() / cams.len() as f64;
    let spread = cams.iter().map(|c| (c.origin() - mean).abs().max_element()).fold(0.0, f64::max);
    for ((x, y), c) in tv.iter().zip(&bv).zip(&cams) {
        assert_same_camera(&x.camera, &y.camera, "text vs binary");
        assert_eq!(x.image, y.image);
        let mut want = c.clone();
        want.c2w.w_axis = ((c.origin() - mean) / spread).extend(1.0);
        let m = (x.camera.c2w - want.c2w).to_cols_array().iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(m < 1e-9, "COLMAP pose to camera-to-world: off by {m}");
    }
    // The box holds the normalised sparse points, padded; the scene goes on beyond it (a
    // capture's room), unlike a synthetic scene's.
    assert!(t.unbounded && b.unbounded);
    assert!(!load(&nsvf("colmap-vs-nsvf"), None).unwrap().unbounded);
    let sb = t.scene_box.unwrap();
    for p in fixtures::points() {
        let q = (p - mean) / spread;
        assert!((0..3).all(|i| sb.lo[i] < q[i] && q[i] < sb.hi[i]), "{q} outside {sb:?}");
    }
}

#[test]
fn colmap_layouts_portrait_frames_and_mixed_sizes() {
    let cams = fixtures::cameras(3);
    // `sparse/` directly.
    let d = scratch!("colmap-flat");
    let images: Vec<_> = (0..3).map(|i| fixtures::picture(i, fixtures::W, fixtures::H)).collect();
    fixtures::colmap(&d.join("sparse"), &d.join("images"), &cams, &Distortion::default(), &images, false);
    assert_eq!(load(&d, None).unwrap().train.len(), 2);
    // One camera shared by every image.
    let cameras = d.join("sparse/cameras.txt");
    let one: String =
        std::fs::read_to_string(&cameras).unwrap().lines().take(2).map(|l| format!("{l}\n")).collect();
    std::fs::write(&cameras, one).unwrap();
    let images = d.join("sparse/images.txt");
    let text = std::fs::read_to_string(&images)
        .unwrap()
        .replace(" 2 0001.png", " 1 0001.png")
        .replace(" 3 0002.png", " 1 0002.png");
    std::fs::write(&images, text).unwrap();
    let shared = load(&d, None).unwrap();
    assert!(all_views(&shared).iter().zip(&cams).all(|(v, c)| (v.camera.fx, v.camera.cx) == (c.fx, c.cx)));
    // 3DGS: distorted/sparse/0 + input/, portrait 6x8, one view at twice the size: resized.
    let d = scratch!("colmap-3dgs");
    let mut portrait: Vec<Camera> = cams.iter().map(|c| c.resized(fixtures::H, fixtures::W)).collect();
    portrait[2] = portrait[2].resized(2 * fixtures::H, 2 * fixtures::W);
    let images: Vec<_> =
        portrait.iter().enumerate().map(|(i, c)| fixtures::picture(i, c.width, c.height)).collect();
    fixtures::colmap(
        &d.join("distorted/sparse/0"),
        &d.join("input"),
        &portrait,
        &Distortion::default(),
        &images,
        true,
    );
    let ds = load(&d, None).unwrap();
    for v in all_views(&ds) {
        assert_eq!((v.camera.width, v.camera.height), (fixtures::H, fixtures::W));
        assert_eq!(v.image.as_ref().unwrap().width, fixtures::H);
    }
    assert!((all_views(&ds)[2].camera.fx - portrait[2].fx / 2.0).abs() < 1e-9);
    assert!(ds.warnings.iter().any(|w| w.contains("resized")), "{:?}", ds.warnings);
}

/// Where the distorted normalised point (xd, yd) comes from: the model inverted by
/// fixed-point iterations (converges for the mild distortion of a real lens).
fn undistort_point(d: &Distortion, xd: f64, yd: f64) -> (f64, f64) {
    let (mut x, mut y) = (xd, yd);
    for _ in 0..50 {
        let (dx, dy) = d.distort(x, y);
        x += xd - dx;
        y += yd - dy;
    }
    (x, y)
}

#[test]
fn distortion_round_trip() {
    // A smooth pattern over the undistorted image plane, photographed through a lens.
    let (w, h) = (64u32, 48u32);
    let mut cam = Camera::look_at(DVec3::new(0.0, -3.0, 0.5), DVec3::ZERO, DVec3::Z, 50.0, w, h);
    cam.fy = 52.0;
    cam.cx = 31.0;
    let pattern = |x: f64, y: f64| {
        [
            128.0 + 100.0 * (6.0 * x).sin(),
            128.0 + 100.0 * (5.0 * y).cos(),
            128.0 + 90.0 * (4.0 * (x + y)).sin(),
        ]
    };
    let d = Distortion { k1: -0.12, k2: 0.03, p1: 0.004, p2: -0.003, ..Default::default() };
    let distorted = image::RgbaImage::from_fn(w, h, |px, py| {
        let (x, y) =
            undistort_point(&d, (px as f64 + 0.5 - cam.cx) / cam.fx, (py as f64 + 0.5 - cam.cy) / cam.fy);
        let c = pattern(x, y);
        image::Rgba([c[0].round() as u8, c[1].round() as u8, c[2].round() as u8, 255])
    });
    let dir = scratch!("distortion");
    let cams = vec![cam.clone(), cam.clone()];
    fixtures::colmap(
        &dir.join("sparse/0"),
        &dir.join("images"),
        &cams,
        &d,
        &[distorted.clone(), distorted.clone()],
        false,
    );
    let ds = load(&dir, None).unwrap();
    let img = ds.train[0].image.as_ref().unwrap();
    let (mut err, mut n, mut raw_err, mut kept_err) = (0.0, 0.0, 0.0, 0.0);
    for py in 4..h - 4 {
        for px in 4..w - 4 {
            let want = pattern((px as f64 + 0.5 - cam.cx) / cam.fx, (py as f64 + 0.5 - cam.cy) / cam.fy);
            let i = ((py * w + px) * 4) as usize;
            for (c, want) in want.iter().enumerate() {
                err += (img.rgba[i + c] as f64 - want).abs();
                raw_err += (ds.val[0].image.as_ref().unwrap().rgba[i + c] as f64 - want).abs();
                kept_err += (distorted.as_raw()[i + c] as f64 - want).abs();
            }
            n += 3.0;
        }
    }
    let (err, raw_err, kept_err) = (err / n, raw_err / n, kept_err / n);
    assert!(err < 2.5, "undistorted image is off by {err:.2} on average");
    assert_eq!(err, raw_err, "both views undistort alike");
    // Left distorted, the picture would be far off: the test can tell.
    assert!(kept_err > 4.0 * err, "distorted {kept_err:.2} vs undistorted {err:.2}");

    // Shrunk as it loads (the distortion removed after the box filter), the pattern is where
    // the smaller camera looks, as near as a box filter of a smooth pattern allows.
    let half = load_with(&dir, None, &wgnerf_tests::with!(LoadOptions::default(), downscale = 2)).unwrap();
    let (small, sc) = (half.train[0].image.as_ref().unwrap(), &half.train[0].camera);
    let (mut err, mut kept_err, mut n) = (0.0, 0.0, 0.0);
    let kept = image::imageops::resize(&distorted, w / 2, h / 2, image::imageops::FilterType::Triangle);
    for py in 2..h / 2 - 2 {
        for px in 2..w / 2 - 2 {
            let want = pattern((px as f64 + 0.5 - sc.cx) / sc.fx, (py as f64 + 0.5 - sc.cy) / sc.fy);
            let i = ((py * (w / 2) + px) * 4) as usize;
            for (c, want) in want.iter().enumerate() {
                err += (small.rgba[i + c] as f64 - want).abs();
                kept_err += (kept.as_raw()[i + c] as f64 - want).abs();
            }
            n += 3.0;
        }
    }
    let (err, kept_err) = (err / n, kept_err / n);
    assert!(err < 1.0 && kept_err > 4.0 * err, "shrunk: undistorted {err:.2}, distorted {kept_err:.2}");
}

#[test]
fn ngp_problems() {
    let cams = fixtures::cameras(3);
    let d = scratch!("ngp-bad");
    let ok = |extra: &str| fixtures::ngp(&d, &cams, extra);
    ok(r#", "camera_model": "OPENCV_FISHEYE""#);
    refused(&d, None, "transforms.json", "camera_model OPENCV_FISHEYE is not supported");
    ok("");
    let text = std::fs::read_to_string(d.join("transforms.json")).unwrap();
    std::fs::write(d.join("transforms.json"), text.replacen("\"aabb_scale\": 4", "\"aabb_scale\": -4", 1))
        .unwrap();
    refused(&d, None, "transforms.json", "aabb_scale -4 is not a positive number");
    std::fs::write(d.join("transforms.json"), text.replacen("\"fl_x\": 7", "\"fl_x\": 1e-50", 1)).unwrap();
    refused(&d, None, "transforms.json", "degenerate");
    std::fs::write(d.join("transforms.json"), text.replacen("\"w\": 8", "\"w\": 0", 1)).unwrap();
    refused(&d, None, "transforms.json", "not two positive integers");
    std::fs::write(d.join("transforms.json"), text.replacen("\"frames\"", "\"frame\"", 1)).unwrap();
    refused(&d, None, "transforms.json", "missing field `frames`");
    std::fs::write(d.join("transforms.json"), text.replacen("\"fl_x\": 7", "\"fl_x\": NaN", 1)).unwrap();
    refused(&d, None, "transforms.json", "malformed transforms file");
    std::fs::write(d.join("transforms.json"), text.replacen("\"k1\": 0", "\"k1\": 1e308", 1)).unwrap();
    refused(&d, None, "transforms.json", "out of reach");
    // The second hostile round: a 512 KiB file path is refused with a bounded echo; deep
    // nesting, aabb_scale as a string or 1e400 are malformed; a tiny scale or a huge offset
    // gives a box beyond reach; w without h; a frame listed twice.
    let t =
        |from: &str, to: &str| std::fs::write(d.join("transforms.json"), text.replacen(from, to, 1)).unwrap();
    t("./images/0000.jpg", &"x".repeat(512 << 10));
    let e = load(&d, None).expect_err("a 512 KiB file path").to_string();
    assert!(e.contains("longer than any path") && e.len() < 1000, "{} bytes: {}", e.len(), &e[..200]);
    t("\"frames\"", &format!("\"deep\": {}{}, \"frames\"", "[".repeat(100_000), "]".repeat(100_000)));
    refused(&d, None, "transforms.json", "malformed transforms file");
    for bad in ["\"NaN\"", "1e400"] {
        t("\"aabb_scale\": 4", &format!("\"aabb_scale\": {bad}"));
        refused(&d, None, "transforms.json", "malformed transforms file");
    }
    t("\"aabb_scale\": 4", "\"aabb_scale\": 4, \"scale\": 1e-300");
    refused(&d, None, "transforms.json", "huge");
    t("\"aabb_scale\": 4", "\"aabb_scale\": 4, \"offset\": [1e308, 0, 0]");
    refused(&d, None, "transforms.json", "huge");
    t(", \"h\": 6", "");
    refused(&d, None, "transforms.json", "w without h");
    let first = text.find("{\"file_path\"").unwrap();
    let len = text[first..].find("]]}").unwrap() + 3;
    let frame = &text[first..first + len];
    std::fs::write(d.join("transforms.json"), text.replacen(frame, &format!("{frame}, {frame}"), 1)).unwrap();
    refused(&d, None, "transforms.json", "two views of the same name");
    std::fs::write(d.join("transforms.json"), &text).unwrap();
    std::fs::remove_file(d.join("images/0001.jpg")).unwrap();
    refused(&d, None, "0001.jpg", "missing image");
}

#[test]
fn colmap_problems() {
    let cams = fixtures::cameras(3);
    let d = fixtures::colmap_at(&scratch!("colmap-bad"), &cams, false);
    let cameras = d.join("sparse/0/cameras.txt");
    let text = std::fs::read_to_string(&cameras).unwrap();
    std::fs::write(&cameras, text.replace("OPENCV", "OPENCV_FISHEYE")).unwrap();
    refused(&d, None, "cameras.txt", "model OPENCV_FISHEYE (id 5) is not supported");
    std::fs::write(&cameras, text.replace("OPENCV", "BROWN")).unwrap();
    refused(&d, None, "cameras.txt", "unknown camera model 'BROWN'");
    std::fs::write(&cameras, text.replacen(" 7 ", " nan ", 1)).unwrap();
    refused(&d, None, "cameras.txt", "NaN");
    std::fs::write(&cameras, "# a camera without its height\n1 OPENCV 8\n").unwrap();
    refused(&d, None, "cameras.txt", "line 2: missing height");
    std::fs::write(&cameras, text.replacen(" 7 ", " ", 1)).unwrap();
    refused(&d, None, "cameras.txt", "has 8 parameters, found 7");
    std::fs::write(&cameras, &text).unwrap();
    let images = d.join("sparse/0/images.txt");
    let text = std::fs::read_to_string(&images).unwrap();
    std::fs::write(&images, text.replacen(" 1 0000.png", " 9 0000.png", 1)).unwrap();
    refused(&d, None, "images.txt", "names camera 9");
    std::fs::write(&images, text.replacen("0001.png", "0000.png", 1)).unwrap();
    refused(&d, None, "images.txt", "'0000.png' and '0000.png' are two views of the same name");
    std::fs::write(&images, &text).unwrap();
    std::fs::remove_file(d.join("images/0002.png")).unwrap();
    refused(&d, None, "0002.png", "missing image");

    let d = fixtures::colmap_at(&scratch!("colmap-bad-bin"), &cams, true);
    let file = d.join("sparse/0/points3D.bin");
    let mut bytes = std::fs::read(&file).unwrap();
    bytes[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    std::fs::write(&file, &bytes).unwrap();
    refused(&d, None, "points3D.bin", "more than the");
    bytes.truncate(100);
    bytes[..8].copy_from_slice(&27u64.to_le_bytes());
    std::fs::write(&file, &bytes).unwrap();
    refused(&d, None, "points3D.bin", "27 points at byte 0 is more than the 92 bytes left hold");
    let file = d.join("sparse/0/cameras.bin");
    let mut bytes = std::fs::read(&file).unwrap();
    bytes[16..24].copy_from_slice(&1_000_000u64.to_le_bytes());
    std::fs::write(&file, &bytes).unwrap();
    refused(&d, None, "cameras.bin", "not two positive integers");
}

/// The second round of hostile COLMAP models: duplicate image ids, names that are not UTF-8
/// (refused, not rewritten), no images, a missing POINTS2D line (which would make the next
/// image's line its points and drop that image), camera ids beyond u32; CRLF line ends load.
#[test]
fn colmap_hostile_models() {
    let cams = fixtures::cameras(3);
    let d = fixtures::colmap_at(&scratch!("colmap-hostile-bin"), &cams, true);
    let file = d.join("sparse/0/images.bin");
    let bytes = std::fs::read(&file).unwrap();
    // Each image record: id, 7 pose values, camera id, "000i.png\0", one 2D point.
    let record = 4 + 56 + 4 + 9 + 8 + 24;
    assert_eq!(bytes.len(), 8 + 3 * record);
    let mut dup = bytes.clone();
    dup[8 + record..8 + record + 4].copy_from_slice(&1u32.to_le_bytes());
    std::fs::write(&file, &dup).unwrap();
    refused(&d, None, "images.bin", "image id 1 is listed twice");
    let mut latin = bytes.clone();
    latin[8 + 64] = 0xE9;
    std::fs::write(&file, &latin).unwrap();
    refused(&d, None, "images.bin", "not UTF-8");
    std::fs::write(&file, 0u64.to_le_bytes()).unwrap();
    refused(&d, None, "images.bin", "holds no registered images");

    let d = fixtures::colmap_at(&scratch!("colmap-hostile-txt"), &cams, false);
    let want = load(&d, None).unwrap();
    let sparse = d.join("sparse/0");
    for f in ["cameras.txt", "images.txt", "points3D.txt"] {
        let text = std::fs::read_to_string(sparse.join(f)).unwrap();
        std::fs::write(sparse.join(f), text.replace('\n', "\r\n")).unwrap();
    }
    let crlf = load(&d, None).unwrap();
    let names = |ds: &Dataset| all_views(ds).iter().map(|v| v.name.clone()).collect::<Vec<_>>();
    assert_eq!(names(&crlf), names(&want));
    let images = sparse.join("images.txt");
    let text = std::fs::read_to_string(&images).unwrap();
    std::fs::write(&images, text.replacen("1.5 2.5 0\r\n", "", 1)).unwrap();
    refused(&d, None, "images.txt", "not the POINTS2D line");
    std::fs::write(&images, &text).unwrap();
    let cameras = sparse.join("cameras.txt");
    let text = std::fs::read_to_string(&cameras).unwrap();
    std::fs::write(&cameras, text.replacen("1 OPENCV", "4294967297 OPENCV", 1)).unwrap();
    refused(&d, None, "cameras.txt", "camera id '4294967297' is not valid");
}

#[test]
fn detection_and_forced_formats() {
    let cams = fixtures::cameras(3);
    let d = scratch!("several");
    fixtures::nsvf(&d, &cams);
    fixtures::colmap_at(&d, &cams, true);
    refused(
        &d,
        None,
        "several",
        "holds several datasets: nsvf (intrinsics.txt), colmap (sparse/0/ + images/)",
    );
    assert!(load(&d, Some(Format::Colmap)).unwrap().bounds_from.contains("sparse points"));
    let d = scratch!("collection");
    fixtures::blender(&d.join("lego"), &cams);
    fixtures::ngp(&d.join("fox"), &cams, "");
    refused(&d, None, "collection", "holds 2 of them: fox/ ngp (transforms.json), lego/ blender");
    for (s, f) in [
        ("nsvf", Format::Nsvf),
        ("Blender", Format::Blender),
        ("ngp", Format::Ngp),
        ("COLMAP", Format::Colmap),
    ] {
        assert_eq!(s.parse::<Format>().unwrap(), f);
    }
    assert!("llff".parse::<Format>().unwrap_err().to_string().contains("nsvf, blender, ngp or colmap"));
}

/// A PNG header of a `w`x`h` image followed by a few bytes of nonsense: the size is refused
/// before any decoding.
fn png_header(w: u32, h: u32) -> Vec<u8> {
    fn crc(bytes: &[u8]) -> u32 {
        let mut c = 0xffff_ffffu32;
        for &b in bytes {
            c ^= b as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 { 0xedb8_8320 ^ (c >> 1) } else { c >> 1 };
            }
        }
        !c
    }
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend(w.to_be_bytes());
    ihdr.extend(h.to_be_bytes());
    ihdr.extend([8, 6, 0, 0, 0]);
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    png.extend(13u32.to_be_bytes());
    png.extend(&ihdr);
    png.extend(crc(&ihdr).to_be_bytes());
    png.extend(b"\0\0\0\x10IDATnot really compressed");
    png
}

#[test]
fn hostile_files() {
    let cams = fixtures::cameras(4);
    // A huge image header: refused by its size, before decoding.
    let d = scratch!("huge-png");
    fixtures::blender(&d, &cams);
    std::fs::write(d.join("train/r_0.png"), png_header(23000, 23000)).unwrap();
    refused(&d, None, "r_0.png", "image is 23000x23000, not between 1 and");
    // A folder where a file should be, a device, a FIFO: refused at once, not read.
    let d = scratch!("not-regular");
    fixtures::nsvf(&d, &cams);
    std::fs::remove_file(d.join("bbox.txt")).unwrap();
    std::fs::create_dir(d.join("bbox.txt")).unwrap();
    refused(&d, None, "bbox.txt", "text file is a folder");
    std::fs::remove_dir(d.join("bbox.txt")).unwrap();
    #[cfg(unix)]
    {
        std::fs::remove_file(d.join("rgb/0_0000.png")).unwrap();
        std::os::unix::fs::symlink("/dev/zero", d.join("rgb/0_0000.png")).unwrap();
        refused(&d, None, "0_0000.png", "image is not a regular file");
        std::fs::remove_file(d.join("intrinsics.txt")).unwrap();
        let status = std::process::Command::new("mkfifo").arg(d.join("intrinsics.txt")).status().unwrap();
        assert!(status.success(), "mkfifo");
        let t = std::time::Instant::now();
        refused(&d, None, "intrinsics.txt", "text file is not a regular file");
        assert!(t.elapsed().as_secs() < 2);
    }
    // Two Blender frames naming the same image.
    let d = scratch!("duplicate-frames");
    fixtures::blender(&d, &cams);
    let text = std::fs::read_to_string(d.join("transforms_train.json")).unwrap();
    std::fs::write(d.join("transforms_train.json"), text.replacen("./train/r_1", "./train/r_0", 1)).unwrap();
    refused(
        &d,
        None,
        "transforms_train.json",
        "'./train/r_0' and './train/r_0' are two views of the same name 'r_0'",
    );
    // Images outside the dataset folder: read, and reported.
    let d = scratch!("outside/ds");
    fixtures::blender(&d, &cams);
    std::fs::rename(d.join("train/r_1.png"), d.join("../r_1.png")).unwrap();
    std::fs::write(d.join("transforms_train.json"), text.replacen("./train/r_1", "../r_1", 1)).unwrap();
    let ds = load(&d, None).unwrap();
    assert_eq!(ds.warnings.len(), 1, "{:?}", ds.warnings);
    assert!(
        ds.warnings[0].contains("1 file(s) outside the dataset folder") && ds.warnings[0].contains("r_1.png")
    );
    // Masks named by frames (nerfstudio's) are not read: said, not ignored silently.
    let d = scratch!("masks");
    fixtures::ngp(&d, &cams, "");
    assert!(load(&d, None).unwrap().warnings.is_empty());
    let text = std::fs::read_to_string(d.join("transforms.json")).unwrap();
    let masked = text.replacen(r#""sharpness""#, r#""mask_path": "./masks/0000.png", "sharpness""#, 2);
    std::fs::write(d.join("transforms.json"), masked).unwrap();
    let ds = load(&d, None).unwrap();
    assert!(
        ds.warnings.iter().any(|w| w.contains("2 frames name a mask_path") && w.contains("every pixel")),
        "{:?}",
        ds.warnings
    );
    // A focal length so small the rays are degenerate.
    let d = scratch!("tiny-focal");
    fixtures::nsvf(&d, &cams);
    std::fs::write(d.join("intrinsics.txt"), "1e-50 4 3 0.\n8 6\n").unwrap();
    refused(&d, None, "intrinsics.txt", "degenerate");
    std::fs::write(d.join("intrinsics.txt"), "7 4 3 0.\n70000 6\n").unwrap();
    refused(&d, None, "intrinsics.txt", "not two positive integers");
}

/// A transforms.json whose frames have images of two sizes and no w or h: each camera is its
/// image's size, and the odd one is resized to the most common size, with a warning.
#[test]
fn mixed_image_sizes_without_w_and_h_are_resized() {
    let d = scratch!("ngp-mixed");
    std::fs::create_dir_all(d.join("images")).unwrap();
    let mut frames = Vec::new();
    for (i, (w, h)) in [(8, 6), (8, 6), (16, 12)].into_iter().enumerate() {
        png(&d.join(format!("images/{i}.png")), w, h);
        frames.push(format!(
            r#"{{"file_path": "images/{i}.png", "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,{}],[0,0,0,1]]}}"#,
            4 + i
        ));
    }
    write_transforms(
        &d,
        "transforms.json",
        &format!(r#"{{"camera_angle_x": 0.7, "frames": [{}]}}"#, frames.join(",")),
    );
    let mut opts = LoadOptions::default();
    opts.holdout_every = 0;
    let ds = load_with(&d, None, &opts).unwrap();
    assert_eq!(ds.train.len(), 3);
    for v in &ds.train {
        assert_eq!((v.camera.width, v.camera.height), (8, 6));
        assert_eq!(v.image.as_ref().map(|i| (i.width, i.height)), Some((8, 6)));
        // camera_angle_x over the width, whatever size the image was read at.
        assert!((v.camera.fx - 4.0 / (0.35f64).tan()).abs() < 1e-9, "{}", v.camera.fx);
    }
    assert!(
        ds.warnings.iter().any(|w| w.contains("1 view(s)") && w.contains("resized")),
        "{:?}",
        ds.warnings
    );
}

/// Image kinds a capture may bring, each read as the RGBA8 it shows: grey, grey with alpha,
/// 16-bit RGBA, lossless WebP and a 1×1 image.
#[test]
fn image_kinds_read_as_rgba8() {
    let d = scratch!("image-kinds");
    let (w, h) = (5u32, 4u32);
    let px = |x: u32, y: u32| [(40 * x) as u8, (50 * y) as u8, 200, 255];
    let want: Vec<u8> = (0..h).flat_map(|y| (0..w).flat_map(move |x| px(x, y))).collect();
    let rgba = image::RgbaImage::from_fn(w, h, |x, y| image::Rgba(px(x, y)));
    let grey = image::GrayImage::from_fn(w, h, |x, y| image::Luma([(40 * x + 10 * y) as u8]));
    let grey_want: Vec<u8> = grey.pixels().flat_map(|p| [p[0], p[0], p[0], 255]).collect();
    grey.save(d.join("grey.png")).unwrap();
    let la = image::GrayAlphaImage::from_fn(w, h, |x, _| image::LumaA([90, (60 * x) as u8]));
    la.save(d.join("grey_alpha.png")).unwrap();
    let la_want: Vec<u8> = la.pixels().flat_map(|p| [90, 90, 90, p[1]]).collect();
    let wide = image::ImageBuffer::<image::Rgba<u16>, _>::from_fn(w, h, |x, y| {
        image::Rgba(px(x, y).map(|c| c as u16 * 257))
    });
    wide.save(d.join("wide.png")).unwrap();
    image::DynamicImage::ImageRgba8(rgba.clone()).save(d.join("lossless.webp")).unwrap();
    image::RgbaImage::from_pixel(1, 1, image::Rgba([1, 2, 3, 4])).save(d.join("one.png")).unwrap();
    let read = |n: &str| wgnerf::dataset::read_image(&d.join(n), None).unwrap();
    assert_eq!(read("grey.png").rgba, grey_want);
    assert_eq!(read("grey_alpha.png").rgba, la_want);
    assert_eq!(read("wide.png").rgba, want);
    assert_eq!(read("lossless.webp").rgba, want);
    let one = read("one.png");
    assert_eq!((one.width, one.height, one.rgba), (1, 1, vec![1, 2, 3, 4]));
}

#[test]
fn downscale_shrinks_images_and_intrinsics_together() {
    let d = nsvf("downscale");
    let full = load(&d, None).unwrap();
    let half = load_with(&d, None, &wgnerf_tests::with!(LoadOptions::default(), downscale = 2)).unwrap();
    let (a, b) = (&full.train[0], &half.train[0]);
    // 4x3 by 2: 2x1, the partial bottom row dropped.
    assert_eq!((b.camera.width, b.camera.height), (2, 1));
    assert_eq!(b.image.as_ref().map(|i| (i.width, i.height)), Some((2, 1)));
    assert_eq!(half.test[0].camera.width, 2, "poses without images shrink too");
    // A new pixel's centre looks where its block's centre did.
    for (x, y) in [(0.5, 0.5), (1.5, 0.5), (0.2, 0.9)] {
        let (p, q) = (b.camera.direction_at(x, y), a.camera.direction_at(2.0 * x, 2.0 * y));
        assert!((p.normalize() - q.normalize()).length() < 1e-12, "({x}, {y}): {p} vs {q}");
    }
    for n in [0, 65] {
        let e = load_with(&d, None, &wgnerf_tests::with!(LoadOptions::default(), downscale = n)).unwrap_err();
        assert!(e.to_string().contains(&format!("downscale {n} must be between 1 and 64")), "{e}");
    }
    let e = load_with(&d, None, &wgnerf_tests::with!(LoadOptions::default(), downscale = 4)).unwrap_err();
    assert!(e.to_string().contains("smaller than that"), "{e}");
}

/// Images too large for a budget load shrunk by the least factor that fits it (or the side),
/// every split with them, and say so; images that fit load as they are.
#[test]
fn images_shrink_to_fit_a_memory_budget() {
    // Two training views of 4x3, one held out, one test pose.
    let d = nsvf("fit");
    let per_view = 4 * 3 * 4;
    let fit = |bytes: u64, max_side: u32, downscale: u32| {
        let budget = wgnerf::dataset::ImageBudget { bytes, max_side, max_images: 2 };
        let opts = wgnerf_tests::with!(LoadOptions::default(), downscale = downscale, fit = Some(budget));
        load_with(&d, None, &opts)
    };
    let full = load(&d, None).unwrap();
    let fits = fit(2 * per_view, 4, 1).unwrap();
    assert_eq!((fits.downscale, fits.train[0].camera.clone()), (1, full.train[0].camera.clone()));
    assert!(fits.warnings.is_empty(), "{:?}", fits.warnings);
    // Over by a byte or a pixel a side: 2 (2x1, a quarter of the bytes); from a chosen
    // downscale that fits, that one.
    for (bytes, side, from) in [(2 * per_view - 1, 4, 1), (2 * per_view, 3, 1), (per_view, 4, 2)] {
        let small = fit(bytes, side, from).unwrap();
        assert_eq!(small.downscale, 2, "budget {bytes}, side {side}, from {from}");
        for (a, b) in all_views(&full).iter().zip(all_views(&small)) {
            assert_eq!((b.camera.width, b.camera.height), (2, 1));
            assert_eq!(b.image.as_ref().map(|i| (i.width, i.height)), a.image.as_ref().map(|_| (2, 1)));
            assert!((b.camera.fx - a.camera.fx / 2.0).abs() < 1e-12);
        }
        assert_eq!(small.train[0].image, full.train[0].image.as_ref().map(|i| i.downscaled(2).unwrap()));
        let said = small.warnings.iter().any(|w| w.contains("loaded at --downscale 2 (2x1)"));
        assert_eq!(said, from == 1, "{:?}", small.warnings);
    }
    let e = fit(7, 4, 1).unwrap_err();
    assert!(e.to_string().contains("do not fit 0 MiB even at --downscale 3"), "{e}");
    // More training images than the texture array's layers: refused, however they fit.
    let budget = wgnerf::dataset::ImageBudget { bytes: u64::MAX, max_side: u32::MAX, max_images: 1 };
    let opts = wgnerf_tests::with!(LoadOptions::default(), fit = Some(budget));
    let e = load_with(&d, None, &opts).unwrap_err().to_string();
    assert!(e.contains("2 training images, over the 1 the GPU's texture array holds"), "{e}");
}

#[test]
fn the_box_filter_weights_colour_by_alpha() {
    let mut r = wgnerf_tests::rng("box_filter");
    let (w, h, n) = (7u32, 5u32, 2u32);
    let rgba: Vec<u8> = (0..w * h * 4).map(|_| (r.next_u64() % 256) as u8).collect();
    let mut img = wgnerf::dataset::Image { width: w, height: h, rgba };
    // A block with no alpha at all keeps its plain colour.
    for p in [0usize, 1, 7, 8] {
        img.rgba[4 * p + 3] = 0;
    }
    let small = img.downscaled(n).unwrap();
    assert_eq!((small.width, small.height), (3, 2));
    // Shrinking by nothing, past a side, or bytes that are not the size are refused.
    for bad in [0, 6] {
        assert!(img.downscaled(bad).is_err(), "shrunk {bad} times");
    }
    let short = wgnerf::dataset::Image { rgba: img.rgba[..8].to_vec(), ..img.clone() };
    assert!(short.downscaled(2).unwrap_err().to_string().contains("holds 8 bytes"));
    assert!(short.resized(3, 3).is_err() && img.resized(0, 3).is_err());
    for y in 0..2usize {
        for x in 0..3usize {
            let px: Vec<&[u8]> = (0..4)
                .map(|k| {
                    let (sx, sy) = (2 * x + k % 2, 2 * y + k / 2);
                    &img.rgba[4 * (sy * w as usize + sx)..][..4]
                })
                .collect();
            let alpha: f64 = px.iter().map(|p| p[3] as f64).sum();
            let got = &small.rgba[4 * (y * 3 + x)..][..4];
            for c in 0..3 {
                let want = if alpha > 0.0 {
                    px.iter().map(|p| p[c] as f64 * p[3] as f64).sum::<f64>() / alpha
                } else {
                    px.iter().map(|p| p[c] as f64).sum::<f64>() / 4.0
                };
                assert!(
                    (got[c] as f64 - want).abs() <= 0.5 + 1e-9,
                    "({x}, {y}) channel {c}: {} vs {want}",
                    got[c]
                );
            }
            assert!((got[3] as f64 - alpha / 4.0).abs() <= 0.5 + 1e-9);
        }
    }
}

/// A new run on opaque images (a capture's) gets the distortion loss, one on images with alpha
/// keeps none, and a weight already set is kept.
#[test]
fn opaque_images_fit_the_capture_distortion_loss() {
    use wgnerf::models::ngp::{NgpConfig, CAPTURE_DISTORTION_LOSS};
    let with_alpha = wgnerf::scene::builtin(wgnerf::scene::SceneViews::new(24, 24, 3, 1, 1));
    assert!(with_alpha.train.iter().any(|v| v.image.as_ref().unwrap().has_alpha()));
    let mut opaque = with_alpha.clone();
    for v in &mut opaque.train {
        for p in v.image.as_mut().unwrap().rgba.chunks_mut(4) {
            p[3] = 255;
        }
    }
    let fitted = |data: &Dataset, weight: f32| {
        let mut c = NgpConfig::default();
        c.distortion_loss = weight;
        c.fit_to(data).unwrap();
        c.distortion_loss
    };
    assert_eq!(fitted(&with_alpha, 0.0), 0.0);
    assert_eq!(fitted(&opaque, 0.0), CAPTURE_DISTORTION_LOSS);
    assert_eq!(fitted(&opaque, 0.05), 0.05);
}

/// Contracted space gets `CAPTURE_MIN_ALPHA` where no threshold is set, the box keeps none;
/// the threshold in force is capped by the occupancy grid's mean density, and a grid without
/// one (none measured, or a NaN) skips nothing.
#[test]
fn contracted_space_skips_faint_samples() {
    use wgnerf::models::ngp::{NgpConfig, CAPTURE_MIN_ALPHA};
    let data = wgnerf::scene::builtin(wgnerf::scene::SceneViews::new(24, 24, 3, 1, 1));
    let fitted = |contract: bool, min_alpha: f32| {
        let mut c = NgpConfig::default();
        c.min_alpha = min_alpha;
        c.fit_to_contracting(&data, contract).unwrap();
        c
    };
    assert_eq!(fitted(false, 0.0).min_alpha, 0.0);
    let c = fitted(true, 0.0);
    assert_eq!(c.min_alpha, CAPTURE_MIN_ALPHA);
    assert_eq!(fitted(true, 0.05).min_alpha, 0.05);
    assert_eq!(c.skipped_alpha(1.0), CAPTURE_MIN_ALPHA);
    assert_eq!(c.skipped_alpha(CAPTURE_MIN_ALPHA / 4.0), CAPTURE_MIN_ALPHA / 4.0);
    assert_eq!(c.skipped_alpha(0.0), 0.0);
    assert_eq!(c.skipped_alpha(f32::NAN), 0.0);
    for bad in [-0.1, 1.0, f32::NAN] {
        let err = wgnerf_tests::with!(c.clone(), min_alpha = bad).validate().unwrap_err().to_string();
        assert!(err.contains("min_alpha"), "{bad}: {err}");
    }
}

/// `splits_itself` tells, before any image is read, which layouts split their views (so that
/// `holdout_every` does not apply), as the loaders then do.
#[test]
fn layouts_that_split_their_views_are_told_before_loading() {
    let cams = fixtures::cameras(9);
    let splits = |d: &std::path::Path, format| wgnerf::dataset::splits_itself(d, format).unwrap();
    let nsvf = scratch!("splits-nsvf");
    fixtures::nsvf(&nsvf, &cams);
    let blender = scratch!("splits-blender");
    fixtures::blender(&blender, &cams);
    assert!(splits(&nsvf, None) && splits(&blender, None) && splits(&blender, Some(Format::Ngp)));
    let ngp = scratch!("splits-ngp");
    fixtures::ngp(&ngp, &cams, "");
    let colmap = fixtures::colmap_at(&scratch!("splits-colmap"), &cams, false);
    assert!(!splits(&ngp, None) && !splits(&colmap, None));
    // The loaders agree: holdout_every splits the last two only.
    let mut opts = wgnerf::LoadOptions::default();
    opts.holdout_every = 3;
    for (d, own) in [(&nsvf, true), (&blender, true), (&ngp, false), (&colmap, false)] {
        let (a, b) = (load(d, None).unwrap(), wgnerf::dataset::load_with(d, None, &opts).unwrap());
        assert_eq!(
            a.val.len() == b.val.len(),
            own,
            "{}: {} and {} held out",
            d.display(),
            a.val.len(),
            b.val.len()
        );
    }
}
