//! NSVF: `intrinsics.txt`, `pose/*.txt` (camera-to-world, OpenCV axes), `rgb/*`, optional
//! `bbox.txt`; the split is the file-name prefix (`0_` train, `1_` val, `2_` test).

use std::path::{Path, PathBuf};

use glam::DVec3;

use super::{
    check_box, check_camera, check_intrinsic, check_pose, check_size, has_ext, image_job, is_image, list_dir,
    parse_floats, read_text, stem, with_images, Dataset, Names, Pixels, Split, View, SYNTHETIC_BOUNDS,
};
use crate::camera::Camera;
use crate::error::{Error, Result};

pub(super) fn load(root: &Path, pixels: Pixels) -> Result<Dataset> {
    let ipath = root.join("intrinsics.txt");
    let text = read_text(&ipath)?;
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    let shape = "expected a first line 'f cx cy 0.' and a last line 'W H'";
    if lines.len() < 2 {
        return Err(Error::bad_file(&ipath, shape));
    }
    let first = parse_floats(&ipath, lines[0])?;
    let last = parse_floats(&ipath, lines[lines.len() - 1])?;
    if first.len() < 3 || last.len() != 2 {
        return Err(Error::bad_file(&ipath, shape));
    }
    let focal = check_intrinsic(&ipath, "focal length", first[0])?;
    let cx = check_intrinsic(&ipath, "cx", first[1])?;
    let cy = check_intrinsic(&ipath, "cy", first[2])?;
    let (width, height) = check_size(&ipath, last[0], last[1])?;
    check_camera(
        &ipath,
        "all",
        &Camera { c2w: glam::DMat4::IDENTITY, fx: focal, fy: focal, cx, cy, width, height },
    )?;

    let pose_dir = root.join("pose");
    let rgb_dir = root.join("rgb");
    let mut poses: Vec<PathBuf> = list_dir(&pose_dir)?.into_iter().filter(|p| has_ext(p, "txt")).collect();
    poses.sort();
    if poses.is_empty() {
        return Err(Error::dataset(&pose_dir, "no pose files (*.txt)"));
    }
    let images: Vec<PathBuf> = if rgb_dir.is_dir() { list_dir(&rgb_dir)? } else { Vec::new() };
    for img in &images {
        let stem = stem(img);
        if is_image(img) && !pose_dir.join(format!("{stem}.txt")).exists() {
            return Err(Error::bad_file(img, format!("has no pose file pose/{stem}.txt")));
        }
    }
    let mut ds = Dataset::empty(
        root,
        &format!("NSVF convention ({}, {}): no bbox.txt", SYNTHETIC_BOUNDS.0, SYNTHETIC_BOUNDS.1),
    );
    let mut views = Vec::new();
    // Pose files whose extensions differ in case only (`a.txt`, `a.TXT`) would be two views.
    let mut names = Names::default();
    for pose_path in poses {
        let name = stem(&pose_path);
        names.add(&pose_dir, &name, &pose_path.display().to_string())?;
        let split = match name.split('_').next() {
            Some("0") => Split::Train,
            Some("1") => Split::Val,
            Some("2") => Split::Test,
            _ => continue, // other prefixes (e.g. extra paths) are not part of a split
        };
        let text = read_text(&pose_path)?;
        let nums: Vec<f64> =
            text.lines().map(|l| parse_floats(&pose_path, l)).collect::<Result<Vec<_>>>()?.concat();
        let c2w = check_pose(&pose_path, &nums)?;
        let camera = Camera { c2w, fx: focal, fy: focal, cx, cy, width, height };
        let mut found = images.iter().filter(|p| stem(p) == name && is_image(p));
        let img_path = found.next().cloned();
        if let (Some(a), Some(b)) = (&img_path, found.next()) {
            return Err(Error::bad_file(
                a,
                format!("and {} are both images of pose {name}: keep one", b.display()),
            ));
        }
        let job = match (&img_path, split) {
            (Some(p), _) => image_job(p, &camera, &Default::default(), pixels),
            (None, Split::Test) => None,
            (None, _) => {
                return Err(Error::bad_file(
                    rgb_dir.join(format!("{name}.png")),
                    "missing image for a training or validation pose",
                ))
            }
        };
        views.push((split, View { name, camera, image: None }, job));
    }
    for (split, view) in with_images(views, pixels)? {
        ds.push(split, view);
    }
    let bbox = root.join("bbox.txt");
    if bbox.exists() {
        let v = parse_floats(&bbox, &read_text(&bbox)?)?;
        if v.len() < 6 {
            return Err(Error::bad_file(&bbox, "expected 'x0 y0 z0 x1 y1 z1 [voxel size]'"));
        }
        ds.scene_box = Some(check_box(&bbox, DVec3::new(v[0], v[1], v[2]), DVec3::new(v[3], v[4], v[5]))?);
        if !ds.train.is_empty() {
            ds.bounds_from_scene_box(&bbox, "bbox.txt")?;
        }
    }
    Ok(ds)
}
