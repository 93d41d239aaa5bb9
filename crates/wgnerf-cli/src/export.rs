//! `export mesh`: the surface where a checkpoint's density crosses a threshold, as a binary PLY
//! with vertex colours — density sampled on an N³ grid over the ngp model's scene cube on the
//! GPU, marching cubes on the CPU, colours from the field at the vertices.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

use clap::{Parser, Subcommand};
use wgnerf::mesh::{mesh_from_density, write_ply};
use wgnerf::Checkpoint;
use wgnerf::{Error, Result};
use wgnerf::{Model, ModelConfig, RenderOptions};

use crate::run_folder::RunFolder;
use crate::{progress_bar, GpuArgs};

#[derive(Parser, Debug, Clone)]
#[command(name = "export", version, about = "Export what a wgnerf checkpoint learnt.")]
pub struct ExportArgs {
    #[command(subcommand)]
    pub what: Export,
}

#[derive(Subcommand, Debug, Clone)]
pub enum Export {
    /// A triangle mesh of the density's level set, vertex-coloured, as binary PLY.
    Mesh(MeshArgs),
}

/// The default --threshold: σ = 25 per world unit makes a layer 0.04 units thick 63% opaque,
/// about where an instant-ngp-style field's solid surfaces begin (empty space trains far below).
pub const DEFAULT_THRESHOLD: f32 = 25.0;

#[derive(clap::Args, Debug, Clone)]
pub struct MeshArgs {
    /// A run folder (its checkpoint) or a checkpoint file of an ngp model.
    #[arg(long, value_name = "RUN_DIR_OR_FILE")]
    pub checkpoint: PathBuf,
    /// The PLY file to write (float x y z in world units, uchar red green blue).
    #[arg(long, value_name = "FILE.ply")]
    pub out: PathBuf,
    /// Density samples per side of the scene cube (16 to 1024).
    #[arg(long, value_name = "N", default_value_t = 256)]
    pub resolution: u32,
    /// The surface: density σ (per world unit) at this value; inside is denser.
    #[arg(long, value_name = "SIGMA", default_value_t = DEFAULT_THRESHOLD)]
    pub threshold: f32,
    /// Mesh only what lies inside this box, in world coordinates: XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX
    /// (the viewer's crop panel shows the flag of its box).
    #[arg(long, value_name = "BOX", value_parser = crate::parse_crop, allow_hyphen_values = true)]
    pub crop: Option<wgnerf::dataset::Aabb>,
    #[command(flatten)]
    pub gpu: GpuArgs,
}

pub fn run(args: ExportArgs) -> Result<()> {
    match args.what {
        Export::Mesh(m) => mesh(m),
    }
}

/// Refuses an `--out` the mesh could not be written to, before any work: a folder, or in a
/// folder that cannot be made or written (a probe file is created there and removed; clap
/// refuses an empty one).
fn check_out(out: &std::path::Path) -> Result<()> {
    if out.is_dir() {
        return Err(Error::bad_file(out, "--out is a folder: name the .ply file to write"));
    }
    if std::fs::symlink_metadata(out).is_ok() && !wgnerf::mesh::written_by_wgnerf(out) {
        return Err(Error::bad_file(
            out,
            "exists and is not a mesh wgnerf wrote: move it or choose another --out",
        ));
    }
    let dir = out.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let probe = dir.join(format!(".wgnerf-write-probe-{}", std::process::id()));
    std::fs::File::create(&probe)
        .map_err(|e| Error::bad_file(out, format!("--out cannot be written: {e}")))?;
    std::fs::remove_file(&probe).map_err(|e| Error::io(&probe, e))
}

/// Points evaluated per call into the model: bounds host memory for the points and paces the
/// progress report.
const POINTS_PER_CALL: u64 = 1 << 20;

/// The `--resolution`s a mesh takes (its help states them).
const RESOLUTIONS: std::ops::RangeInclusive<u32> = 16..=1024;

fn mesh(args: MeshArgs) -> Result<()> {
    if args.gpu.handle_list() {
        return Ok(());
    }
    let signals = crate::signals::Signals::install("no mesh was written")?;
    let n = args.resolution;
    if !RESOLUTIONS.contains(&n) {
        return Err(Error::config(format!(
            "--resolution {n} must lie in {}..={}",
            RESOLUTIONS.start(),
            RESOLUTIONS.end()
        )));
    }
    let t = args.threshold;
    if !t.is_finite() || t < 0.0 {
        return Err(Error::config(format!("--threshold {t} must be a finite density σ >= 0")));
    }
    check_out(&args.out)?;
    let file = if args.checkpoint.is_dir() {
        RunFolder { dir: args.checkpoint.clone() }.checkpoint_or_explain()?
    } else {
        args.checkpoint.clone()
    };
    let ck = Checkpoint::load(&file)?;
    let cube = match &ck.model {
        ModelConfig::Ngp(c) => c.cube,
        ModelConfig::Seed(_) => None,
    };
    let Some(cube) = cube else {
        return Err(Error::bad_file(
            &file,
            format!(
                "export mesh needs an ngp checkpoint with a scene cube (this is a {} model's)",
                ck.model.name()
            ),
        ));
    };
    let points = (n as u64).pow(3);
    let mut grid: Vec<f32> = Vec::new();
    usize::try_from(points).ok().and_then(|p| grid.try_reserve_exact(p).ok()).ok_or_else(|| {
        Error::config(format!(
            "--resolution {n}: no memory for {points} densities ({} MiB)",
            (points * 4) >> 20
        ))
    })?;
    let model = Model::from_checkpoint(args.gpu.open()?, &ck, RenderOptions::default())?;
    eprintln!(
        "meshing step {} of {}: {n}³ grid over the cube at {:?} side {}, {points} points, threshold σ = {t}",
        ck.state.step,
        file.display(),
        cube.lo,
        cube.size
    );
    let start = Instant::now();
    let crop = args.crop.map(|c| cube.crop_to_unit(&c));
    densities(&model, n, crop, &mut grid, &signals)?;
    let (lo_d, hi_d) =
        grid.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    eprintln!("densities in {:.1} s: σ from {lo_d} to {hi_d}", start.elapsed().as_secs_f64());
    let hi = cube.lo.map(|l| l + cube.size);
    let mut mesh = mesh_from_density(&grid, [n; 3], cube.lo, hi, t)?;
    drop(grid);
    if mesh.triangles.is_empty() {
        eprintln!(
            "warning: no surface at σ = {t} (densities {lo_d} to {hi_d}): pass a --threshold between them"
        );
    }
    let unit: Vec<[f32; 3]> =
        mesh.positions.iter().map(|p| std::array::from_fn(|a| (p[a] - cube.lo[a]) / cube.size)).collect();
    let rgb = model.colours(&unit)?;
    // `colors` visits the vertices in order: hand it the colours computed for them in one go.
    let mut colour = rgb.into_iter();
    mesh.colors(|_| colour.next().unwrap_or([0.0; 3]));
    write_ply(&args.out, &mesh)?;
    println!(
        "{} vertices, {} triangles in {:.1} s -> {}",
        mesh.positions.len(),
        mesh.triangles.len(),
        start.elapsed().as_secs_f64(),
        args.out.display()
    );
    Ok(())
}

/// Fills `grid` (x fastest) with σ at sample (i, j, k) = unit point (i, j, k) / (n - 1), whole
/// z slices per call, reporting progress over points: a bar on a terminal, lines otherwise.
/// The density at each of `n`³ grid points over the cube, 0 outside `crop` (unit coordinates)
/// so that the surface closes at the box.
fn densities(
    model: &Model,
    n: u32,
    crop: Option<([f32; 3], [f32; 3])>,
    grid: &mut Vec<f32>,
    signals: &crate::signals::Signals,
) -> Result<()> {
    let total = (n as u64).pow(3);
    let slice = (n as u64).pow(2);
    let slices_per_call = (POINTS_PER_CALL / slice).max(1) as u32;
    let bar = progress_bar(total, "{elapsed_precise} [{bar:30}] {percent}% ETA {eta_precise} densities");
    let terminal = std::io::stderr().is_terminal();
    if !terminal {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let step = 1.0 / (n - 1) as f32;
    let mut reported = 0;
    for z0 in (0..n).step_by(slices_per_call as usize) {
        signals.exit_if_received();
        let z1 = (z0 + slices_per_call).min(n);
        let points: Vec<[f32; 3]> = (z0..z1)
            .flat_map(|z| (0..n).flat_map(move |y| (0..n).map(move |x| [x, y, z].map(|i| i as f32 * step))))
            .collect();
        let sigma = model.densities(&points)?;
        grid.extend(points.iter().zip(sigma).map(|(p, s)| match crop {
            Some((lo, hi)) if (0..3).any(|a| p[a] < lo[a] || p[a] > hi[a]) => 0.0,
            _ => s,
        }));
        let done = grid.len() as u64;
        bar.set_position(done);
        // Without a terminal, a line every tenth of the way.
        let tenth = done * 10 / total;
        if !terminal && tenth > reported {
            reported = tenth;
            eprintln!("densities: {done} of {total} points ({}%)", done * 100 / total);
        }
    }
    bar.finish_and_clear();
    Ok(())
}

#[cfg(test)]
mod tests {
    use clap::Args;

    /// `--resolution`'s help states the range the check takes.
    #[test]
    fn resolution_help_states_the_checked_range() {
        let cmd = super::MeshArgs::augment_args(clap::Command::new("t"));
        let arg = cmd.get_arguments().find(|a| a.get_id() == "resolution").unwrap();
        let help = arg.get_help().unwrap().to_string();
        let want = format!("({} to {})", super::RESOLUTIONS.start(), super::RESOLUTIONS.end());
        assert!(help.contains(&want), "{help}");
    }
}
