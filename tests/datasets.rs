//! Bad datasets are refused with an error naming the file and the problem. Needs no GPU.

use std::path::{Path, PathBuf};

use wgnerf::dataset::{load, Format};
use wgnerf_tests::scratch;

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

#[test]
fn missing_image() {
    let d = nsvf("missing-image");
    std::fs::remove_file(d.join("rgb/0_train_0001.png")).unwrap();
    refused(&d, None, "0_train_0001.png", "missing image");
}

#[test]
fn corrupt_image() {
    let d = nsvf("corrupt-image");
    std::fs::write(d.join("rgb/0_train_0000.png"), b"\x89PNG\r\n\x1a\nnot really").unwrap();
    refused(&d, None, "0_train_0000.png", "not a readable image");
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

#[test]
fn empty_training_split() {
    let d = nsvf("no-train");
    for n in ["0_train_0000", "0_train_0001"] {
        std::fs::remove_file(d.join(format!("pose/{n}.txt"))).unwrap();
        std::fs::remove_file(d.join(format!("rgb/{n}.png"))).unwrap();
    }
    refused(&d, None, "no-train", "training split is empty");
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
