//! Marching cubes on an analytic sphere, and the PLY file it writes. Needs no GPU.

use std::collections::HashMap;

use wgnerf::mesh::{mesh_from_density, write_ply, Mesh};
use wgnerf_tests::scratch;

const RES: u32 = 33;
const RADIUS: f32 = 0.61;

/// Density falling off with the distance from (0.05, -0.03, 0.02) in the box [-1, 1]³: the
/// surface at threshold 1 is the sphere of `RADIUS`.
fn sphere() -> Mesh {
    let c = [0.05f32, -0.03, 0.02];
    let step = 2.0 / (RES - 1) as f32;
    let mut grid = Vec::new();
    for z in 0..RES {
        for y in 0..RES {
            for x in 0..RES {
                let p = [x, y, z].map(|i| -1.0 + step * i as f32);
                let d = (0..3).map(|a| (p[a] - c[a]).powi(2)).sum::<f32>().sqrt();
                grid.push(2.0 - d / RADIUS);
            }
        }
    }
    mesh_from_density(&grid, [RES; 3], [-1.0; 3], [1.0; 3], 1.0).unwrap()
}

#[test]
fn sphere_mesh_is_on_the_sphere_closed_and_outward() {
    let mesh = sphere();
    assert!(mesh.triangles.len() > 500, "{} triangles", mesh.triangles.len());
    let c = [0.05f32, -0.03, 0.02];
    let dist = |p: &[f32; 3]| (0..3).map(|a| (p[a] - c[a]).powi(2)).sum::<f32>().sqrt();
    // Linear interpolation of a linear-in-distance density is off by at most the chord's sag.
    let tol = 0.01;
    for (i, p) in mesh.positions.iter().enumerate() {
        assert!((dist(p) - RADIUS).abs() < tol, "vertex {i} at distance {}", dist(p));
    }
    // Every edge in both directions exactly once: closed, manifold, consistently wound.
    let mut directed: HashMap<(u32, u32), u32> = HashMap::new();
    for t in &mesh.triangles {
        for k in 0..3 {
            *directed.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
        }
    }
    for (&(a, b), &n) in &directed {
        assert_eq!(n, 1, "edge {a}->{b} used {n} times");
        assert_eq!(directed.get(&(b, a)), Some(&1), "edge {a}-{b} is a border or flipped");
    }
    let (v, e, f) = (mesh.positions.len() as i64, directed.len() as i64 / 2, mesh.triangles.len() as i64);
    assert_eq!(v - e + f, 2, "Euler characteristic of a sphere");
    // Outward winding: the signed volume is the ball's.
    let volume: f64 = mesh
        .triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| glam::DVec3::from(mesh.positions[i as usize].map(f64::from)));
            a.dot(b.cross(c)) / 6.0
        })
        .sum();
    let ball = 4.0 / 3.0 * std::f64::consts::PI * (RADIUS as f64).powi(3);
    assert!((volume - ball).abs() < 0.03 * ball, "volume {volume} vs {ball}");
}

#[test]
fn bad_grids_are_refused() {
    let grid = vec![0.0; 8];
    assert!(mesh_from_density(&grid, [2, 2, 3], [0.0; 3], [1.0; 3], 0.5)
        .unwrap_err()
        .to_string()
        .contains("12"));
    assert!(mesh_from_density(&grid, [1, 2, 4], [0.0; 3], [1.0; 3], 0.5).is_err());
    assert!(mesh_from_density(&grid, [2; 3], [0.0; 3], [0.0, 1.0, 1.0], 0.5).is_err());
    assert!(mesh_from_density(&grid, [2; 3], [0.0; 3], [1.0; 3], f32::NAN).is_err());
    let nan = vec![f32::NAN; 8];
    assert!(mesh_from_density(&nan, [2; 3], [0.0; 3], [1.0; 3], 0.5).unwrap().triangles.is_empty());
}

/// A minimal reader of what `write_ply` writes: the header's lines, positions, colours, faces.
fn read_ply(bytes: &[u8]) -> (Vec<String>, Mesh) {
    let end = bytes.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let header: Vec<String> = std::str::from_utf8(&bytes[..end]).unwrap().lines().map(String::from).collect();
    let count = |what: &str| -> usize {
        header.iter().find_map(|l| l.strip_prefix(&format!("element {what} "))).unwrap().parse().unwrap()
    };
    let colored = header.iter().any(|l| l == "property uchar red");
    let mut at = end;
    let mut take = |n: usize| {
        at += n;
        &bytes[at - n..at]
    };
    let mut mesh = Mesh::default();
    let mut colors = Vec::new();
    for _ in 0..count("vertex") {
        mesh.positions.push([0, 1, 2].map(|_| f32::from_le_bytes(take(4).try_into().unwrap())));
        if colored {
            colors.push(<[u8; 3]>::try_from(take(3)).unwrap());
        }
    }
    for _ in 0..count("face") {
        assert_eq!(take(1), [3]);
        mesh.triangles.push([0, 1, 2].map(|_| i32::from_le_bytes(take(4).try_into().unwrap()) as u32));
    }
    assert_eq!(at, bytes.len(), "trailing bytes");
    mesh.colors = colored.then_some(colors);
    (header, mesh)
}

#[test]
fn ply_round_trips() {
    let mut mesh = sphere();
    let dir = scratch!("mesh");
    let path = dir.join("plain.ply");
    write_ply(&path, &mesh).unwrap();
    let (header, back) = read_ply(&std::fs::read(&path).unwrap());
    assert_eq!(&header[..2], ["ply", "format binary_little_endian 1.0"]);
    assert_eq!(back, mesh);
    mesh.colors(|p| [p[0] + 0.5, f32::NAN, 2.0]);
    let path = dir.join("colored.ply");
    write_ply(&path, &mesh).unwrap();
    let (header, back) = read_ply(&std::fs::read(&path).unwrap());
    assert!(header.iter().any(|l| l == "property uchar blue"));
    assert_eq!(back, mesh);
    let c = back.colors.as_ref().unwrap();
    assert!(c.iter().all(|c| c[1] == 0 && c[2] == 255), "NaN is 0, 2 clips to 255");
    // Sizes are checked before anything is written.
    mesh.triangles.push([0, 1, mesh.positions.len() as u32]);
    let err = write_ply(&dir.join("bad.ply"), &mesh).unwrap_err().to_string();
    assert!(err.contains("bad.ply") && err.contains("indexes past"), "{err}");
}
