//! Orbits and nerfstudio camera paths, against their definitions. Needs no GPU.

use glam::{DMat4, DVec3};
use wgnerf::camera::{look_inward, Camera};
use wgnerf::camera_path::{fit_orbit, orbit, read_camera_path, write_camera_path};
use wgnerf_tests::scratch;

fn template() -> Camera {
    let mut c = Camera::look_at(DVec3::new(4.0, 0.0, 1.0), DVec3::ZERO, DVec3::Z, 50.0, 64, 48);
    c.fx = 51.0;
    c.fy = 51.0;
    c
}

#[test]
fn orbit_poses_keep_distance_elevation_and_look_at_the_centre() {
    let center = DVec3::new(0.3, -0.2, 0.5);
    let up = DVec3::new(0.0, 0.1, 1.0).normalize();
    let cams = orbit(12, center, 3.5, 25.0, up, &template()).unwrap();
    assert_eq!(cams.len(), 12);
    let mut angles = Vec::new();
    for (k, c) in cams.iter().enumerate() {
        let v = c.origin() - center;
        assert!((v.length() - 3.5).abs() < 1e-9, "pose {k}: distance {}", v.length());
        let elevation = (v.dot(up) / v.length()).asin().to_degrees();
        assert!((elevation - 25.0).abs() < 1e-9, "pose {k}: elevation {elevation}");
        // OpenCV axes: z forward at the centre, y down (against up), a right-handed rotation.
        let z = c.c2w.z_axis.truncate();
        assert!((z + v.normalize()).length() < 1e-9, "pose {k} looks away from the centre");
        assert!(c.c2w.y_axis.truncate().dot(up) < 0.0, "pose {k} is upside down");
        assert!(c.c2w.x_axis.truncate().dot(up).abs() < 1e-9, "pose {k} is rolled");
        assert!((glam::DMat3::from_mat4(c.c2w).determinant() - 1.0).abs() < 1e-9);
        assert_eq!((c.fx, c.width, c.height), (51.0, 64, 48), "template intrinsics");
        let flat = v - up * v.dot(up);
        let e1 = up.any_orthonormal_vector();
        angles.push(flat.dot(up.cross(e1)).atan2(flat.dot(e1)));
    }
    // Evenly spaced: neighbours 30° apart.
    for k in 0..12 {
        let step = (angles[(k + 1) % 12] - angles[k]).rem_euclid(std::f64::consts::TAU).to_degrees();
        assert!((step - 30.0).abs() < 1e-6, "step {k}: {step}°");
    }
    assert!(orbit(0, center, 1.0, 0.0, up, &template()).is_err());
    assert!(orbit(3, center, f64::NAN, 0.0, up, &template()).is_err());
    assert!(orbit(3, center, 1.0, 90.0, up, &template()).is_err());
}

#[test]
fn orbit_fit_recovers_the_circle_the_cameras_sit_on() {
    let center = DVec3::new(1.0, 2.0, -0.5);
    let cams = orbit(7, center, 4.0, 30.0, DVec3::Z, &template()).unwrap();
    let fit = fit_orbit(&cams).unwrap();
    assert!((fit.center - center).length() < 1e-9, "centre {:?}", fit.center);
    assert!((fit.radius - 4.0).abs() < 1e-9);
    assert!((fit.elevation_deg - 30.0).abs() < 1e-9);
    assert!((fit.up - DVec3::Z).length() < 1e-9);
    let parallel = vec![template(); 3];
    assert!(fit_orbit(&parallel).unwrap_err().to_string().contains("parallel"));
    assert!(fit_orbit(&[]).is_err());
}

/// `cam` turned to look the other way from where it stands (a half turn about its up axis).
fn turned(cam: &Camera) -> Camera {
    let (x, y, z) = (cam.c2w.x_axis, cam.c2w.y_axis, cam.c2w.z_axis);
    Camera { c2w: DMat4::from_cols(-x, y, -z, cam.c2w.w_axis), ..cam.clone() }
}

/// Cameras around an object look inward; the same cameras turned outward, a ring at the
/// centre looking out, cameras all looking one way, or a quarter turned away do not.
#[test]
fn cameras_around_an_object_look_inward() {
    let around = orbit(12, DVec3::new(0.3, -0.2, 0.5), 3.5, 25.0, DVec3::Z, &template()).unwrap();
    assert!(look_inward(&around));
    let builtin = wgnerf::scene::builtin(wgnerf::scene::SceneViews::new(32, 32, 20, 0, 0));
    assert!(look_inward(&builtin.training_views().0), "the built-in scene's cameras");
    let outward: Vec<Camera> = around.iter().map(turned).collect();
    assert!(!look_inward(&outward), "the ring turned outward");
    let room = orbit(12, DVec3::ZERO, 0.2, 0.0, DVec3::Z, &template()).unwrap();
    assert!(!look_inward(&room.iter().map(turned).collect::<Vec<_>>()), "a ring at the centre looking out");
    assert!(!look_inward(&vec![template(); 4]), "parallel axes");
    // One of 12 turned away (under a tenth) still looks inward; three do not.
    let mut some = around.clone();
    some[4] = turned(&some[4]);
    assert!(look_inward(&some), "one camera of 12 turned away");
    some[0] = turned(&some[0]);
    some[8] = turned(&some[8]);
    assert!(!look_inward(&some), "three cameras of 12 turned away");
}

#[test]
fn camera_path_round_trips() {
    let cams = orbit(5, DVec3::new(0.0, 0.0, 0.2), 3.0, 20.0, DVec3::Z, &template()).unwrap();
    let path = scratch!("camera_path").join("path.json");
    write_camera_path(&path, &cams).unwrap();
    let back = read_camera_path(&path).unwrap();
    assert_eq!(back.len(), cams.len());
    for (a, b) in cams.iter().zip(&back) {
        assert!(a.c2w.abs_diff_eq(b.c2w, 1e-12), "{:?} vs {:?}", a.c2w, b.c2w);
        assert!((a.fy - b.fy).abs() < 1e-9 && (a.fx - b.fx).abs() < 1e-9);
        assert_eq!((a.cx, a.cy, a.width, a.height), (b.cx, b.cy, b.width, b.height));
    }
    // OpenGL axes in the file: the camera looks down its -z, y up.
    let file: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let m: Vec<f64> = file["camera_path"][0]["camera_to_world"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let gl = DMat4::from_cols_array(&m.try_into().unwrap()).transpose();
    assert!((gl.z_axis.truncate() + cams[0].c2w.z_axis.truncate()).length() < 1e-12);
    assert_eq!(file["render_width"], 64);
    assert_eq!(file["render_height"], 48);
}

#[test]
fn bad_camera_paths_are_refused_naming_the_file() {
    let dir = scratch!("camera_path_bad");
    let good = |m: &str| {
        format!(
            r#"{{"render_width": 8, "render_height": 6, "camera_path": [{{"camera_to_world": {m}, "fov": 50, "aspect": 1.33}}]}}"#
        )
    };
    let identity = "[1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]";
    let cases = [
        (good("[1,0,0,0, 0,1,0,0, 0,0,1,0]"), "12 numbers"),
        (good("[1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,2]"), "last row"),
        (good("[2,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]"), "not orthonormal"),
        // A scaled rotation of determinant 1 (x twice, y half).
        (good("[2,0,0,0, 0,0.5,0,0, 0,0,1,0, 0,0,0,1]"), "not orthonormal"),
        (good("[-1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]"), "reflection"),
        (good(identity).replace("\"fov\": 50", "\"fov\": 180"), "fov"),
        // Below 180 degrees, but rays over nearly a half-space.
        (good(identity).replace("\"fov\": 50", "\"fov\": 179.9"), "fov 179.9 at 8x6): focal length fx"),
        (good(identity).replace("1.33", "-1"), "aspect"),
        (good(identity).replace("\"render_width\": 8", "\"render_width\": 0"), "render_width"),
        (good(identity).replace("\"fov\": 50", "\"fov\": NaN"), "not a camera path"),
        (good(identity).replace("\"fov\": 50", "\"fov\": 1e999"), "not a camera path"),
        // Finite, but beyond what the renderers' f32 holds.
        (good(identity).replace("\"fov\": 50", "\"fov\": 1e-300"), "not between 0.001 and 180"),
        (good("[1,0,0,1e300, 0,1,0,0, 0,0,1,0, 0,0,0,1]"), "beyond 1e7"),
        (r#"{"render_width": 8, "render_height": 6, "camera_path": []}"#.to_string(), "no cameras"),
        (good(identity).replacen('{', r#"{"camera_type": "equirectangular", "#, 1), "not supported"),
        (good(identity).replacen('{', r#"{"camera_type": "fisheye", "#, 1), "not supported"),
    ];
    for (i, (text, problem)) in cases.iter().enumerate() {
        let path = dir.join(format!("bad{i}.json"));
        std::fs::write(&path, text).unwrap();
        let err = read_camera_path(&path).unwrap_err().to_string();
        assert!(err.contains(&format!("bad{i}.json")) && err.contains(problem), "case {i}: {err}");
    }
    let path = dir.join("perspective.json");
    std::fs::write(&path, good(identity).replacen('{', r#"{"camera_type": "perspective", "#, 1)).unwrap();
    assert_eq!(read_camera_path(&path).unwrap().len(), 1);
    let path = dir.join("good.json");
    std::fs::write(&path, good(identity)).unwrap();
    let cam = &read_camera_path(&path).unwrap()[0];
    // fov 50° over 6 rows.
    assert!((cam.fy - 3.0 / (25f64.to_radians()).tan()).abs() < 1e-12);
    assert_eq!(cam.c2w.z_axis.truncate(), DVec3::NEG_Z, "OpenGL's -z is where the camera looks");
}
