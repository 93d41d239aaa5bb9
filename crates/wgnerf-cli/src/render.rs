//! `render`: renders the poses of a split from a checkpoint, tile by tile, with a PSNR table
//! where ground truth exists.

use std::path::PathBuf;

use clap::Parser;
use serde_json::json;
use wgnerf::checkpoint::{self, Checkpoint};
use wgnerf::dataset::Split;
use wgnerf::renderer::{RenderSettings, Renderer, DEFAULT_TILE_RAYS};
use wgnerf::training::view_psnr;
use wgnerf::{picture, Error, Result};

use crate::run_folder::RunFolder;
use crate::{progress_bar, write_json, DataArgs, GpuArgs};

#[derive(Parser, Debug, Clone)]
#[command(name = "render", version, about = "Render novel views from a wgnerf checkpoint.")]
pub struct RenderArgs {
    /// A run folder (its checkpoint and config.json) or a checkpoint file.
    #[arg(long, value_name = "RUN_DIR_OR_FILE")]
    pub checkpoint: PathBuf,
    #[command(flatten)]
    pub data: DataArgs,
    /// Which poses to render.
    #[arg(long, default_value = "test", value_parser = ["train", "val", "test"])]
    pub split: String,
    /// Output folder: <view>.png, <view>_depth.png, psnr.json (and <view>.exr with --exr).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Render at this width (intrinsics scaled); default the dataset's.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub width: Option<u32>,
    /// Render at this height (intrinsics scaled); default the dataset's.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub height: Option<u32>,
    /// Near bound [the checkpoint's].
    #[arg(long)]
    pub near: Option<f32>,
    /// Far bound [the checkpoint's].
    #[arg(long)]
    pub far: Option<f32>,
    /// Only these views (comma-separated names).
    #[arg(long, value_delimiter = ',')]
    pub views: Vec<String>,
    /// Also write <view>.exr: float premultiplied colour (R, G, B), opacity (A) and depth (Z).
    #[arg(long)]
    pub exr: bool,
    /// Render at most this many views.
    #[arg(long)]
    pub limit: Option<usize>,
    /// Rays per tile at most: bounds GPU memory whatever the image size.
    #[arg(long, default_value_t = DEFAULT_TILE_RAYS, value_parser = clap::value_parser!(u32).range(1..))]
    pub tile_rays: u32,
    #[command(flatten)]
    pub gpu: GpuArgs,
}

pub fn run(args: RenderArgs) -> Result<()> {
    if args.gpu.handle_list() {
        return Ok(());
    }
    let ck = Checkpoint::load(&args.checkpoint)?;
    let ck_file = checkpoint::resolve(&args.checkpoint);
    // Data: --data, else what the checkpoint's run folder trained on.
    let source = if args.data.data.is_some() {
        args.data.source()?
    } else {
        let dir = ck_file.parent().map(|p| p.to_path_buf()).unwrap_or_default();
        if !dir.join("config.json").exists() {
            return Err(Error::config(format!(
                "{} has no config.json beside it: pass --data",
                ck_file.display()
            )));
        }
        RunFolder::read_config(&dir)?.data
    };
    let dataset = source.load()?;
    let split: Split = args.split.parse()?;
    let mut views: Vec<_> = dataset
        .split(split)
        .iter()
        .filter(|v| args.views.is_empty() || args.views.contains(&v.name))
        .cloned()
        .collect();
    if let Some(n) = args.limit {
        views.truncate(n);
    }
    if views.is_empty() {
        return Err(Error::dataset(&dataset.source, format!("no {} views to render", args.split)));
    }
    let wgnerf::model::ModelConfig::Seed(c) = &ck.model;
    let (near, far) = (args.near.unwrap_or(c.near), args.far.unwrap_or(c.far));
    let ctx = args.gpu.open()?;
    let layout = c.net.layout()?;
    let renderer = Renderer::new(
        ctx.clone(),
        &layout,
        RenderSettings { samples: c.samples, near, far, background: c.background, tile_rays: args.tile_rays },
    )?;
    let params = ctx.storage_init("params", &ck.state.params);
    std::fs::create_dir_all(&args.out).map_err(|e| Error::io(&args.out, e))?;
    eprintln!(
        "rendering {} {} views of step {} into {}",
        views.len(),
        args.split,
        ck.state.step,
        args.out.display()
    );
    let bar = progress_bar(views.len() as u64, "{elapsed_precise} [{bar:30}] view {pos}/{len} {msg}");
    let mut table = Vec::new();
    let start = std::time::Instant::now();
    for v in &views {
        let cam = match (args.width, args.height) {
            (None, None) => v.camera.clone(),
            (w, h) => {
                let w = w.unwrap_or_else(|| {
                    (v.camera.width as f64 * h.unwrap() as f64 / v.camera.height as f64).round() as u32
                });
                let h = h.unwrap_or_else(|| {
                    (v.camera.height as f64 * w as f64 / v.camera.width as f64).round() as u32
                });
                v.camera.resized(w, h)
            }
        };
        bar.set_message(format!("{} ({}x{})", v.name, cam.width, cam.height));
        let t0 = std::time::Instant::now();
        let sub = bar.clone();
        let rendered = renderer.render(&params, &cam, &mut |done, total| {
            sub.set_message(format!("{} {:.0}%", v.name, 100.0 * done as f64 / total as f64));
        })?;
        let seconds = t0.elapsed().as_secs_f64();
        picture::save(&picture::rgb_image(&rendered), &args.out.join(format!("{}.png", v.name)))?;
        picture::save(
            &picture::depth_image(&rendered, near, far),
            &args.out.join(format!("{}_depth.png", v.name)),
        )?;
        if args.exr {
            picture::save_exr(&rendered, c.background, &args.out.join(format!("{}.exr", v.name)))?;
        }
        // Ground truth only compares at its own resolution.
        let psnr = if cam.width == v.camera.width && cam.height == v.camera.height {
            view_psnr(&rendered, v)
        } else {
            None
        };
        // Without a terminal the bar is hidden: say each finished view instead.
        if bar.is_hidden() {
            eprintln!("view {}/{}: {} in {seconds:.1} s", table.len() + 1, views.len(), v.name);
        }
        table.push((v.name.clone(), psnr, seconds));
        bar.inc(1);
    }
    bar.finish_and_clear();
    let total = start.elapsed().as_secs_f64();
    let scored: Vec<f64> = table.iter().filter_map(|r| r.1).collect();
    if !scored.is_empty() {
        println!("{:<24} {:>9} {:>9}", "view", "PSNR dB", "seconds");
        for (name, psnr, s) in &table {
            println!("{name:<24} {:>9} {s:>9.2}", psnr.map_or("-".into(), |p| format!("{p:.2}")));
        }
    }
    let mean = (!scored.is_empty()).then(|| scored.iter().sum::<f64>() / scored.len() as f64);
    if let Some(m) = mean {
        println!("{:<24} {m:>9.2}", "mean");
    }
    write_json(
        &args.out.join("psnr.json"),
        &json!({
            "step": ck.state.step,
            "split": args.split,
            "views": table.iter().map(|(n, p, s)| json!({"view": n, "psnr": p, "seconds": s})).collect::<Vec<_>>(),
            "mean_psnr": mean,
            "seconds": total,
            "adapter": ctx.adapter,
        }),
    )?;
    println!("{} views in {total:.1} s -> {}", table.len(), args.out.display());
    Ok(())
}
