//! Small datasets written from known cameras, in every format the loaders read, for
//! `datasets.rs`, `fuzz_loaders.rs` and `end_to_end.rs` (which uses only some of them).

use std::path::{Path, PathBuf};

use glam::{DMat3, DMat4, DQuat, DVec3};
use wgnerf::camera::Camera;
use wgnerf::dataset::undistort::Distortion;

pub const W: u32 = 8;
pub const H: u32 = 6;

/// The scene's cameras: `n` views on a circle of radius 3 about the origin, looking at it.
pub fn cameras(n: usize) -> Vec<Camera> {
    (0..n)
        .map(|i| {
            let a = i as f64 / n as f64 * std::f64::consts::TAU;
            let eye = DVec3::new(3.0 * a.cos(), 3.0 * a.sin(), 1.0);
            let mut c = Camera::look_at(eye, DVec3::ZERO, DVec3::Z, 7.0, W, H);
            c.cx = 4.25;
            c.cy = 2.75;
            c
        })
        .collect()
}

/// A pixel pattern that tells views apart.
pub fn picture(i: usize, w: u32, h: u32) -> image::RgbaImage {
    image::RgbaImage::from_fn(w, h, |x, y| {
        image::Rgba([(x * 30 + i as u32 * 7) as u8, (y * 40) as u8, (i * 50) as u8, 255])
    })
}

fn rows(m: DMat4) -> String {
    let r = |i: usize| format!("[{}, {}, {}, {}]", m.col(0)[i], m.col(1)[i], m.col(2)[i], m.col(3)[i]);
    format!("[{}, {}, {}, {}]", r(0), r(1), r(2), r(3))
}

/// OpenCV camera axes to OpenGL's, as transforms files store them.
pub fn gl(c: &Camera) -> DMat4 {
    c.c2w * DMat4::from_diagonal(glam::DVec4::new(1.0, -1.0, -1.0, 1.0))
}

pub fn nsvf(d: &Path, cams: &[Camera]) {
    std::fs::create_dir_all(d.join("pose")).unwrap();
    std::fs::create_dir_all(d.join("rgb")).unwrap();
    let c = &cams[0];
    std::fs::write(
        d.join("intrinsics.txt"),
        format!("{} {} {} 0.\n0. 0. 0.\n0.\n1.\n{W} {H}\n", c.fx, c.cx, c.cy),
    )
    .unwrap();
    std::fs::write(d.join("bbox.txt"), "-1 -1 -1 1 1 1 0.1\n").unwrap();
    for (i, c) in cams.iter().enumerate() {
        let name = format!("{}_{i:04}", if i % 4 == 3 { 1 } else { 0 });
        let m = c.c2w;
        let text: String = (0..4)
            .map(|r| format!("{} {} {} {}\n", m.col(0)[r], m.col(1)[r], m.col(2)[r], m.col(3)[r]))
            .collect();
        std::fs::write(d.join(format!("pose/{name}.txt")), text).unwrap();
        picture(i, W, H).save(d.join(format!("rgb/{name}.png"))).unwrap();
    }
}

pub fn blender(d: &Path, cams: &[Camera]) {
    std::fs::create_dir_all(d.join("train")).unwrap();
    let frames: Vec<String> = cams
        .iter()
        .enumerate()
        .map(|(i, c)| {
            picture(i, W, H).save(d.join(format!("train/r_{i}.png"))).unwrap();
            format!(r#"{{"file_path": "./train/r_{i}", "transform_matrix": {}}}"#, rows(gl(c)))
        })
        .collect();
    let angle = 2.0 * (0.5 * W as f64 / cams[0].fx).atan();
    let text = format!(r#"{{"camera_angle_x": {angle}, "frames": [{}]}}"#, frames.join(",\n"));
    std::fs::write(d.join("transforms_train.json"), text).unwrap();
}

/// A colmap2nerf-style `transforms.json` (JPEG images, `aabb_scale` 4, per-file intrinsics
/// and zero distortion, extra fields per frame) with `extra` added to the top level.
pub fn ngp(d: &Path, cams: &[Camera], extra: &str) {
    std::fs::create_dir_all(d.join("images")).unwrap();
    let frames: Vec<String> = cams
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let rgb = image::DynamicImage::ImageRgba8(picture(i, W, H)).to_rgb8();
            rgb.save(d.join(format!("images/{i:04}.jpg"))).unwrap();
            format!(
                r#"{{"file_path": "./images/{i:04}.jpg", "sharpness": 31.5, "transform_matrix": {}}}"#,
                rows(gl(c))
            )
        })
        .collect();
    let c = &cams[0];
    let text = format!(
        r#"{{"camera_angle_x": 1.0, "fl_x": {}, "fl_y": {}, "cx": {}, "cy": {}, "w": {W}, "h": {H},
        "k1": 0, "k2": 0, "k3": 0, "k4": 0, "p1": 0, "p2": 0, "is_fisheye": false, "aabb_scale": 4{extra},
        "frames": [{}]}}"#,
        c.fx,
        c.fy,
        c.cx,
        c.cy,
        frames.join(",\n")
    );
    std::fs::write(d.join("transforms.json"), text).unwrap();
}

/// COLMAP's world-to-camera quaternion (w, x, y, z) and translation of `c`.
pub fn colmap_pose(c: &Camera) -> ([f64; 4], [f64; 3]) {
    let r = DMat3::from_mat4(c.c2w).transpose();
    let q = DQuat::from_mat3(&r);
    let t = -(r * c.c2w.w_axis.truncate());
    ([q.w, q.x, q.y, q.z], t.to_array())
}

/// The sparse points: a grid in [-0.5, 0.5]³.
pub fn points() -> Vec<DVec3> {
    (0..27).map(|i| DVec3::new((i % 3) as f64, (i / 3 % 3) as f64, (i / 9) as f64) * 0.5 - 0.5).collect()
}

/// The parameters of a COLMAP OPENCV camera for `c` and `d`.
fn opencv(c: &Camera, d: &Distortion) -> [f64; 8] {
    [c.fx, c.fy, c.cx, c.cy, d.k1, d.k2, d.p1, d.p2]
}

/// A COLMAP model of `cams` (one OPENCV camera each, distortion `d`) in `sparse` (text or
/// binary), the images (`images[i]`) in `image_dir`, the sparse points `points()`.
pub fn colmap(
    sparse: &Path,
    image_dir: &Path,
    cams: &[Camera],
    d: &Distortion,
    images: &[image::RgbaImage],
    binary: bool,
) {
    colmap_with_points(sparse, image_dir, cams, d, images, &points(), binary);
}

/// `colmap` with the sparse points `pts`.
pub fn colmap_with_points(
    sparse: &Path,
    image_dir: &Path,
    cams: &[Camera],
    d: &Distortion,
    images: &[image::RgbaImage],
    pts: &[DVec3],
    binary: bool,
) {
    std::fs::create_dir_all(sparse).unwrap();
    std::fs::create_dir_all(image_dir).unwrap();
    for (i, img) in images.iter().enumerate() {
        img.save(image_dir.join(format!("{i:04}.png"))).unwrap();
    }
    if binary {
        let mut b = (cams.len() as u64).to_le_bytes().to_vec();
        for (i, c) in cams.iter().enumerate() {
            b.extend((i as u32 + 1).to_le_bytes());
            b.extend(4u32.to_le_bytes());
            b.extend((c.width as u64).to_le_bytes());
            b.extend((c.height as u64).to_le_bytes());
            opencv(c, d).iter().for_each(|v| b.extend(v.to_le_bytes()));
        }
        std::fs::write(sparse.join("cameras.bin"), b).unwrap();
        let mut b = (cams.len() as u64).to_le_bytes().to_vec();
        for (i, c) in cams.iter().enumerate() {
            let (q, t) = colmap_pose(c);
            b.extend((i as u32 + 1).to_le_bytes());
            q.iter().chain(&t).for_each(|v| b.extend(v.to_le_bytes()));
            b.extend((i as u32 + 1).to_le_bytes());
            b.extend(format!("{i:04}.png\0").as_bytes());
            b.extend(1u64.to_le_bytes());
            [1.5f64, 2.5].iter().for_each(|v| b.extend(v.to_le_bytes()));
            b.extend(0i64.to_le_bytes());
        }
        std::fs::write(sparse.join("images.bin"), b).unwrap();
        let mut b = (pts.len() as u64).to_le_bytes().to_vec();
        for (i, p) in pts.iter().enumerate() {
            b.extend((i as u64).to_le_bytes());
            p.to_array().iter().for_each(|v| b.extend(v.to_le_bytes()));
            b.extend([10u8, 20, 30]);
            b.extend(0.5f64.to_le_bytes());
            b.extend(1u64.to_le_bytes());
            b.extend(1u32.to_le_bytes());
            b.extend(0u32.to_le_bytes());
        }
        std::fs::write(sparse.join("points3D.bin"), b).unwrap();
    } else {
        let mut text = String::from("# Camera list with one line of data per camera:\n");
        for (i, c) in cams.iter().enumerate() {
            let p: Vec<String> = opencv(c, d).iter().map(|v| v.to_string()).collect();
            text += &format!("{} OPENCV {} {} {}\n", i + 1, c.width, c.height, p.join(" "));
        }
        std::fs::write(sparse.join("cameras.txt"), text).unwrap();
        let mut text = String::from("# Image list with two lines of data per image:\n");
        for (i, c) in cams.iter().enumerate() {
            let (q, t) = colmap_pose(c);
            text += &format!(
                "{} {} {} {} {} {} {} {} {} {i:04}.png\n",
                i + 1,
                q[0],
                q[1],
                q[2],
                q[3],
                t[0],
                t[1],
                t[2],
                i + 1
            );
            // Some images have no 2D points: a blank second line.
            text += if i % 2 == 0 { "1.5 2.5 0\n" } else { "\n" };
        }
        std::fs::write(sparse.join("images.txt"), text).unwrap();
        let mut text = String::from("# 3D point list\n");
        for (i, p) in pts.iter().enumerate() {
            text += &format!("{i} {} {} {} 10 20 30 0.5 1 0\n", p.x, p.y, p.z);
        }
        std::fs::write(sparse.join("points3D.txt"), text).unwrap();
    }
}

/// `colmap` in the usual `sparse/0` + `images/` layout at `d`, pinhole, the pattern pictures.
pub fn colmap_at(d: &Path, cams: &[Camera], binary: bool) -> PathBuf {
    let images: Vec<_> = (0..cams.len()).map(|i| picture(i, W, H)).collect();
    colmap(&d.join("sparse/0"), &d.join("images"), cams, &Distortion::default(), &images, binary);
    d.to_path_buf()
}
