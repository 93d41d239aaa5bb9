//! `train`: fits a NeRF to a dataset (or the built-in scene) and keeps everything in a run
//! folder.
//!
//! Settings come in layers, later ones winning: the defaults, `--preset`, `--config FILE`,
//! the flags. A setting is one row of the `settings!` table: its help, name and type, where
//! it lives in config.json, whether `--resume` may change it, which models have it and its
//! help heading. Its default and its range are the library's (`wgnerf::trainer::defaults`, the
//! configurations' `validate`); `--help` shows the defaults from there.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

use clap::{Args, Parser};
use serde::{Deserialize, Serialize};
use serde_json::{json, Map, Value};
use wgnerf::dataset::Format;
use wgnerf::trainer::{self as training, EvalEvent, LogEvent, Observer, Schedule, Trainer};
use wgnerf::{picture, Checkpoint, Error, GpuContext, ModelConfig, NgpConfig, Result, TrainConfig};

use crate::run_folder::{is_run_file_name, RunConfig, RunFolder, RunSchedule};
use crate::signals::{self, Signals};
use crate::{clip, one_line, progress_bar, write_json, DataArgs, DataSource, GpuArgs};

#[derive(Parser, Debug, Clone, Default)]
#[command(name = "train", version, about = "Train a NeRF with WGSL compute shaders (wgpu).")]
pub struct TrainArgs {
    #[command(flatten)]
    pub data: DataArgs,
    /// Run folder: config.json, log.jsonl, checkpoint, pictures, summary.json.
    #[arg(long, value_name = "RUN_DIR", default_value = "runs/latest", help_heading = "Output")]
    pub out: PathBuf,
    /// Continue the run in --out from its checkpoint (its settings given again are accepted).
    #[arg(long, help_heading = "Output")]
    pub resume: bool,
    /// With --resume and --data: continue on another dataset folder than the run's.
    #[arg(long, requires = "resume", help_heading = "Output")]
    pub data_changed: bool,
    /// Start a new run in an --out that holds one, deleting that run's files (only those).
    #[arg(long, conflicts_with = "resume", help_heading = "Output")]
    pub overwrite: bool,
    /// Settings from a TOML or JSON file (flag names as keys, or a run's config.json); flags
    /// override it.
    #[arg(long, value_name = "FILE", help_heading = "Settings")]
    pub config: Option<PathBuf>,
    /// Start from a named set of settings (see the README); --config and flags override it.
    #[arg(long, help_heading = "Settings", value_parser = clap::builder::PossibleValuesParser::new(PRESETS.iter().map(|p| p.0)))]
    pub preset: Option<String>,
    #[command(flatten)]
    pub settings: Settings,
    /// Skip scoring every held-out view at the end (for timing runs).
    #[arg(long, help_heading = "Output")]
    pub no_final_eval: bool,
    /// Watch it learn: open a window on the run as it trains (closing it stops nothing).
    #[cfg(feature = "view")]
    #[arg(long, help_heading = "Output")]
    pub view: bool,
    /// The --view window's size in pixels, WIDTHxHEIGHT.
    #[cfg(feature = "view")]
    #[arg(long, value_name = "WxH", default_value = "800x800", requires = "view", help_heading = "Output", value_parser = crate::view::parse_size)]
    pub view_size: (u32, u32),
    /// Input steps for the --view window to replay (as `view --script`; for tests).
    #[cfg(feature = "view")]
    #[arg(long, value_name = "FILE", requires = "view", hide = true)]
    pub view_script: Option<PathBuf>,
    #[command(flatten)]
    pub gpu: GpuArgs,
}

/// What a live view asks of the training loop between two steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LiveAsk {
    Continue,
    /// Save a checkpoint now.
    Save,
}

/// A window watching a run (`train --view`): it hears of the dataset, each log point and
/// evaluation, and gets the trainer between steps to record its views.
pub trait LiveHook {
    /// Training is about to start on `dataset`, in the run folder `run`.
    fn started(&mut self, dataset: &wgnerf::Dataset, run: &std::path::Path, model: &ModelConfig);
    /// Serves the window between steps; returns what it asks and how long training was
    /// paused (not training time).
    fn between_steps(&mut self, trainer: &mut Trainer) -> Result<(LiveAsk, std::time::Duration)>;
    fn logged(&mut self, event: &LogEvent);
    fn evaluated(&mut self, step: u32, psnr: f64);
}

/// Declares every setting once: its doc comment is its help, then its name and type, its place
/// in config.json, whether `--resume` may change it, which models have it, its help heading
/// and its other clap attributes. From each row come a field of [`Settings`] (a flag, a key of
/// --config files and presets) and a row of [`SETTINGS`]; its default is the library's
/// (`wgnerf::trainer::defaults`), shown in `--help` by [`with_defaults`].
macro_rules! settings {
    ($($(#[doc = $doc:literal])* $key:ident: $ty:ty = ($ptr:literal, $on:ident, $for:ident, $heading:literal) [$($arg:tt)*];)*) => {
        /// The settings a run keeps in config.json; None (or absent in a file) is "not given".
        #[derive(Args, Debug, Clone, Default, Serialize, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub struct Settings {
            /// Dataset folder: only from a --config file (relative to the file's folder).
            #[arg(skip)]
            #[serde(skip_serializing)]
            pub data: Option<PathBuf>,
            /// Dataset layout: only from a --config file.
            #[arg(skip)]
            #[serde(skip_serializing)]
            pub format: Option<String>,
            $(
                $(#[doc = $doc])*
                #[arg(long, help_heading = $heading, $($arg)*)]
                pub $key: Option<$ty>,
            )*
        }

        /// Every field of [`Settings`] (bar data and format): its place in config.json,
        /// whether `--resume` may change it, which models have it.
        const SETTINGS: &[(&str, &str, OnResume, For)] = &[$((stringify!($key), $ptr, OnResume::$on, For::$for),)*];

        impl Settings {
            /// The first given number that is not finite (JSON, which config.json and the
            /// layers merge through, cannot hold one).
            fn non_finite(&self) -> Option<(&'static str, f64)> {
                $(
                    if let Some(v) = self.$key.as_ref().and_then(Finite::non_finite) {
                        return Some((stringify!($key), v));
                    }
                )*
                None
            }
        }
    };
}

/// Floats that are not finite; other values never are.
trait Finite {
    fn non_finite(&self) -> Option<f64> {
        None
    }
}
impl Finite for f64 {
    fn non_finite(&self) -> Option<f64> {
        (!self.is_finite()).then_some(*self)
    }
}
impl Finite for f32 {
    fn non_finite(&self) -> Option<f64> {
        (!self.is_finite()).then_some(*self as f64)
    }
}
impl Finite for u32 {}
impl Finite for bool {}
impl Finite for String {}

/// Whether `--resume` may give a setting another value than the run's.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum OnResume {
    Change,
    Keep,
}

/// Which models a setting applies to.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum For {
    Both,
    Seed,
    Ngp,
}

settings! {
    /// Hold out every Nth view (in name order, from the first) as val, for transforms.json or
    /// COLMAP data without a split of its own; 0 holds out none.
    holdout_every: u32 = ("/data/holdout_every", Keep, Both, "Data") [value_name = "N"];
    /// Shrink every view N times a side before training (a box filter; intrinsics scaled with
    /// it), for captures larger than the model needs: 1 keeps them as they are.
    downscale: u32 = ("/data/downscale", Keep, Both, "Data") [value_name = "N"];
    /// Train until this many steps are done.
    steps: u32 = ("/schedule/steps", Change, Both, "Schedule") [];
    /// Evaluate a held-out view every N steps, 0 for never.
    eval_every: u32 = ("/schedule/eval_every", Change, Both, "Schedule") [];
    /// Write the checkpoint every N steps, 0 for only at the end [--eval-every].
    save_every: u32 = ("/schedule/save_every", Change, Both, "Schedule") [];
    /// Read the loss back every N steps.
    log_every: u32 = ("/schedule/log_every", Change, Both, "Schedule") [];
    /// Stop after this many seconds of training (evaluations excluded) and finish as usual.
    max_seconds: f64 = ("/schedule/max_seconds", Change, Both, "Schedule") [value_name = "SECONDS"];
    /// The model: instant-ngp's (hash grid, occupancy grid, small MLPs) or the seed's vanilla NeRF.
    model: String = ("/model/model", Keep, Both, "Both models") [value_parser = ["ngp", "seed"]];
    /// Samples a step trains on (those its rays visit before they terminate); its ray count
    /// follows from them.
    samples_per_step: u32 = ("/model/samples_per_step", Keep, Ngp, "ngp model") [];
    /// Hash-grid levels [the fewest that grow by at most instant-ngp's factor of 1.38 a level from
    /// --hash-base-res to --hash-finest-res: 16 for 16 to 2048].
    hash_levels: u32 = ("/model/grid/levels", Keep, Ngp, "ngp model") [];
    /// Log2 of a hashed level's table entries.
    hash_table_log2: u32 = ("/model/grid/log2_table", Keep, Ngp, "ngp model") [];
    /// Resolution of the coarsest level.
    hash_base_res: u32 = ("/model/grid/base_resolution", Keep, Ngp, "ngp model") [];
    /// Resolution of the finest level [three cells a training pixel's footprint across the scene
    /// cube, at most 2048].
    hash_finest_res: u32 = ("/model/grid/finest_resolution", Keep, Ngp, "ngp model") [];
    /// Width of the density MLP's hidden layer, a multiple of 8.
    density_hidden: u32 = ("/model/density_hidden", Keep, Ngp, "ngp model") [];
    /// Width of the colour MLP's two hidden layers, a multiple of 8.
    colour_hidden: u32 = ("/model/colour_hidden", Keep, Ngp, "ngp model") [];
    /// Cells per side of the occupancy grid.
    occupancy_res: u32 = ("/model/occupancy_res", Keep, Ngp, "ngp model") [];
    /// March steps along the scene cube's diagonal [two a pixel footprint of the training views at
    /// the cube's centre, 256 to 1024, and at most --samples-per-step / 64 (but 256) so that a
    /// step holds 64 rays across the whole cube].
    steps_per_diagonal: u32 = ("/model/steps_per_diagonal", Keep, Ngp, "ngp model") [];
    /// Rays per pixel side, 1 to 4: a pixel is the mean of N² rays through it, in training and
    /// renders.
    supersample: u32 = ("/model/supersample", Keep, Ngp, "ngp model") [];
    /// Weight of the distortion loss (mip-NeRF 360's; distances in scene-cube diagonals), which
    /// pulls a ray's weights together against floaters [0.01 where the training images are
    /// opaque, as captures are; else 0].
    distortion_loss: f32 = ("/model/distortion_loss", Keep, Ngp, "ngp model") [];
    /// Weight of the sparsity prior, the mean opacity of a march step at random points in occupied
    /// cells, which empties faint density that the images do not hold.
    sparsity_loss: f32 = ("/model/sparsity_loss", Keep, Ngp, "ngp model") [];
    /// Floats of a learned appearance embedding per training image (NeRF-W's), which enters the
    /// colour MLP so that exposure and white balance that change between a capture's images are
    /// not baked into the geometry; held-out views and renders take the mean embedding
    /// (`render --fit-appearance` fits one to half of a view instead). 0 for none, at most 64.
    appearance: u32 = ("/model/appearance", Keep, Ngp, "ngp model") [value_name = "FLOATS"];
    /// Model all of space, not only the scene box: mip-NeRF 360's contraction of what lies
    /// beyond the box (for transforms.json with aabb_scale > 1, beyond instant-ngp's unit
    /// cube), for captures of an object in a room or that look out at a room or a landscape
    /// [true for COLMAP captures, whose box holds the core of their sparse points and not the
    /// room around them (`Dataset::unbounded`; on a phone capture of a plush toy in a room it
    /// scored 27.5 dB held out against 22.5 in the box), and where the training cameras do
    /// not all look inward at one object (`wgnerf::camera::look_inward`); else false, as for
    /// instant-ngp's fox, whose `aabb_scale` 4 box holds its room (0.8 dB below the box)].
    contract: bool = ("/model/contract", Keep, Ngp, "ngp model") [num_args = 0..=1, default_missing_value = "true", value_name = "BOOL"];
    /// Samples whose alpha is below this are empty space in training and renders (nerfacc's
    /// alpha_thre), capped by the occupancy grid's mean density so that early training skips
    /// nothing; 0 for none [0.01 with --contract; else 0].
    min_alpha: f32 = ("/model/min_alpha", Keep, Ngp, "ngp model") [];
    /// Camera refinement: the learning rate of a learned correction of each training image's
    /// pose (rotation in radians, translation in scene-cube sides), decayed as the field's; 0
    /// for none. Held-out views keep their cameras as given.
    camera_lr: f32 = ("/model/camera_lr", Keep, Ngp, "ngp model") [];
    /// Most samples one ray marches through the occupied cells (a longer ray is cut there).
    max_samples_per_ray: u32 = ("/model/max_samples_per_ray", Keep, Ngp, "ngp model") [];
    /// The Huber loss's threshold between its quadratic and linear parts (with --loss huber).
    huber_delta: f32 = ("/model/huber_delta", Keep, Ngp, "ngp model") [];
    /// The photometric loss, l2 or huber.
    loss: String = ("/model/loss", Keep, Ngp, "ngp model") [value_parser = ["l2", "huber"]];
    /// Train on a random background colour per ray where the training images have alpha (opaque
    /// images always train on --background).
    random_background: bool = ("/model/random_background", Keep, Ngp, "ngp model") [num_args = 0..=1, default_missing_value = "true", value_name = "BOOL"];
    /// L2 weight decay of the MLP weights.
    weight_decay: f64 = ("/model/weight_decay", Keep, Ngp, "ngp model") [];
    /// Rays per step.
    batch_rays: u32 = ("/model/batch_rays", Keep, Seed, "seed model") [];
    /// Stratified samples per ray.
    samples: u32 = ("/model/samples", Keep, Seed, "seed model") [];
    /// Positional-encoding frequencies of positions, 0 to switch it off.
    pos_freqs: u32 = ("/model/net/pos_freqs", Keep, Seed, "seed model") [];
    /// Positional-encoding frequencies of view directions, 0 to switch it off.
    dir_freqs: u32 = ("/model/net/dir_freqs", Keep, Seed, "seed model") [];
    /// Neurons per trunk layer.
    hidden: u32 = ("/model/net/hidden", Keep, Seed, "seed model") [];
    /// Trunk layers.
    layers: u32 = ("/model/net/layers", Keep, Seed, "seed model") [];
    /// Concatenate the encoded position again after this many layers, 0 for never.
    skip: u32 = ("/model/net/skip", Keep, Seed, "seed model") [];
    /// Adam learning rate.
    lr: f64 = ("/model/lr", Keep, Both, "Both models") [];
    /// Learning-rate factor per --lr-decay-steps.
    lr_decay: f64 = ("/model/lr_decay", Keep, Both, "Both models") [];
    /// Steps over which the learning rate falls by --lr-decay.
    lr_decay_steps: u32 = ("/model/lr_decay_steps", Keep, Both, "Both models") [];
    /// Decay the learning rate in whole steps rather than smoothly.
    lr_staircase: bool = ("/model/lr_staircase", Keep, Seed, "seed model") [num_args = 0..=1, default_missing_value = "true", value_name = "BOOL"];
    /// Near sampling bound [from bbox.txt, else the dataset's convention].
    near: f32 = ("/model/near", Keep, Seed, "seed model") [];
    /// Far sampling bound [from bbox.txt, else the dataset's convention].
    far: f32 = ("/model/far", Keep, Seed, "seed model") [];
    /// Draw a step's rays from one random training image or from all of them.
    sample_from: String = ("/model/sample_from", Keep, Both, "Both models") [value_parser = ["single", "all"]];
    /// Background grey level (0 black to 1 white) composited behind every ray.
    background: f32 = ("/model/background", Keep, Both, "Both models") [];
    /// Seed of the initial weights and of every random choice.
    seed: u32 = ("/model/seed", Keep, Both, "Both models") [];

}

/// `train`'s command with each setting's help ending in its defaults, read from the library's
/// (`wgnerf::trainer::defaults`) for each model on a dataset and on the built-in scene, on a
/// GPU and on a CPU rasterizer. A help that ends in `[...]` explains a default fitted to the
/// data and is kept.
pub fn with_defaults(cmd: clap::Command) -> clap::Command {
    let gpu = wgnerf::gpu::AdapterSummary {
        name: String::new(),
        backend: String::new(),
        device_type: "DiscreteGpu".into(),
        driver: String::new(),
    };
    let cpu = wgnerf::gpu::AdapterSummary { device_type: "Cpu".into(), ..gpu.clone() };
    let run = |model: &str, builtin: bool, adapter| {
        let (m, s) = training::defaults(model, builtin, adapter).expect("the two models' names");
        json!({
            "model": m,
            "schedule": RunSchedule::of(&s),
            "data": {"holdout_every": wgnerf::LoadOptions::default().holdout_every,
                     "downscale": wgnerf::LoadOptions::default().downscale},
        })
    };
    // (dataset, GPU), (dataset, CPU), (built-in, GPU), (built-in, CPU) for each model.
    let runs = |model| {
        [run(model, false, &gpu), run(model, false, &cpu), run(model, true, &gpu), run(model, true, &cpu)]
    };
    let (ngp, seed) = (runs("ngp"), runs("seed"));
    let text = |runs: &[Value; 4], ptr: &str| -> Option<String> {
        let [dg, dc, bg, bc] =
            runs.each_ref().map(|r| r.pointer(ptr).filter(|v| !v.is_null()).map(|v| shown(Some(v))));
        let mut notes = Vec::new();
        if dc != dg {
            notes.push(format!("CPU rasterizer: {}", shown_opt(&dc)));
        }
        if bg != dg || bc != dc {
            let cpu = if bc != bg { format!(", {} on a CPU", shown_opt(&bc)) } else { String::new() };
            notes.push(format!("built-in scene: {}{cpu}", shown_opt(&bg)));
        }
        let base = dg?;
        Some(if notes.is_empty() { base } else { format!("{base} ({})", notes.join("; ")) })
    };
    SETTINGS.iter().fold(cmd, |cmd, &(key, ptr, _, applies)| {
        let shown = match (applies, key) {
            (For::Ngp, _) | (_, "model") => text(&ngp, ptr),
            (For::Seed, _) => text(&seed, ptr),
            (For::Both, _) => match (text(&ngp, ptr), text(&seed, ptr)) {
                (n, s) if n == s => n,
                (Some(n), Some(s)) => Some(format!("ngp: {n}; seed: {s}")),
                (n, s) => n.or(s),
            },
        };
        cmd.mut_arg(key, |a| {
            let help = a.get_help().map(ToString::to_string).unwrap_or_default();
            match shown {
                Some(d) if !help.ends_with(']') => a.help(format!("{} [{d}]", help.trim_end_matches('.'))),
                _ => a,
            }
        })
    })
}

fn shown_opt(v: &Option<String>) -> &str {
    v.as_deref().unwrap_or("none")
}

/// Named settings (TOML, read like a --config file).
pub const PRESETS: &[(&str, &str)] = &[
    // The seed's model and hyperparameters, also for the built-in scene.
    (
        "seed",
        "model = \"seed\"\nsteps = 50000\neval-every = 500\nlog-every = 100\nbatch-rays = 4096\n\
         samples = 64\npos-freqs = 5\ndir-freqs = 2\nhidden = 128\nlayers = 4\nskip = 2\nlr = 4e-3\n\
         lr-decay = 0.25\nlr-decay-steps = 50000\n",
    ),
    // A quick look: the ngp model with a smaller hash table and fewer levels, 2000 steps.
    (
        "fast",
        "model = \"ngp\"\nsteps = 2000\neval-every = 500\nlog-every = 50\nhash-levels = 12\n\
         hash-table-log2 = 17\nhash-finest-res = 1024\noccupancy-res = 64\n",
    ),
    // instant-ngp's NeRF configuration for its 35,000 steps, at its samples per step.
    (
        "quality",
        "model = \"ngp\"\nsteps = 35000\neval-every = 2000\nlog-every = 200\nsamples-per-step = 262144\n",
    ),
];

/// The setting whose place in config.json is `pointer`.
pub fn setting_at(pointer: &str) -> Option<&'static str> {
    SETTINGS.iter().find(|s| s.1 == pointer).map(|s| s.0)
}

fn flag_name(key: &str) -> String {
    format!("--{}", key.replace('_', "-"))
}

/// A value as a user writes it (strings without quotes).
fn shown(v: Option<&Value>) -> String {
    match v {
        Some(Value::String(s)) => s.clone(),
        Some(Value::Null) | None => "none".into(),
        // An f32 setting widened to f64 (0.10000000149011612) shows as the f32 it is (0.1).
        Some(Value::Number(n))
            if n.as_f64().is_some_and(|f| !n.is_i64() && !n.is_u64() && (f as f32) as f64 == f) =>
        {
            (n.as_f64().expect("a float") as f32).to_string()
        }
        Some(v) => v.to_string(),
    }
}

impl Settings {
    /// Refuses values no run could use, by the library's rules (each setting on the defaults
    /// of the model it applies to) before anything is loaded or written: `origin` names where
    /// they came from ("" for flags).
    fn check(&self, origin: &str) -> Result<()> {
        if let Some((key, v)) = self.non_finite() {
            return Err(Error::config(format!("{origin}{} {v}: must be a finite number", flag_name(key))));
        }
        if let Some(m) = self.max_seconds.filter(|&m| m <= 0.0) {
            return Err(Error::config(format!("{origin}--max-seconds {m}: must be positive")));
        }
        if let Some(f) = &self.format {
            f.parse::<Format>().map_err(|e| Error::config(format!("{origin}format: {e}")))?;
        }
        // Each on the defaults of a model it applies to (shared ones on the run's; one of the
        // other model is refused as such when applied); the seed's sampling bounds come from
        // the data unless both are given.
        let mut given = self.given()?;
        if !(given.contains_key("near") && given.contains_key("far")) {
            given.remove("near");
            given.remove("far");
        }
        let run_kind = self.model.as_deref().unwrap_or("ngp");
        for (kind, own) in [("ngp", For::Ngp), ("seed", For::Seed)] {
            let (model, _) = training::defaults(kind, false, &wgnerf::gpu::AdapterSummary::default())?;
            let mut run = json!({ "model": model });
            let mut applied = false;
            for (key, value) in &given {
                let (_, ptr, _, applies) = SETTINGS.iter().find(|s| s.0 == key).expect("a row per setting");
                let here = *applies == own || (*applies == For::Both && kind == run_kind);
                if let Some(slot) = run.pointer_mut(ptr).filter(|_| here) {
                    *slot = value.clone();
                    applied = true;
                }
            }
            if applied {
                let model: ModelConfig = serde_json::from_value(run["model"].take())
                    .map_err(|e| Error::config(format!("{origin}{}", one_line(&e.to_string()))))?;
                model.validate().map_err(|e| Error::config(format!("{origin}{}", crate::as_flags(e))))?;
            }
        }
        Ok(())
    }

    /// The given settings as (key, value) pairs.
    fn given(&self) -> Result<Map<String, Value>> {
        match serde_json::to_value(self).map_err(|e| Error::config(e.to_string()))? {
            Value::Object(m) => Ok(m.into_iter().filter(|(_, v)| !v.is_null()).collect()),
            _ => unreachable!("Settings serialises as a map"),
        }
    }

    /// Settings from a flat table (keys like the flags, `-` or `_`) or a run's config.json.
    fn from_table(mut table: Map<String, Value>, origin: &str) -> Result<Self> {
        if table.get("model").is_some_and(Value::is_object) {
            let run = Value::Object(table);
            refuse_unapplied(&run, origin)?;
            table = SETTINGS
                .iter()
                .filter_map(|(key, ptr, _, _)| Some((key.to_string(), run.pointer(ptr)?.clone())))
                .chain(
                    [("data", "/data/path"), ("format", "/data/format")]
                        .into_iter()
                        .filter_map(|(key, ptr)| Some((key.to_string(), run.pointer(ptr)?.clone()))),
                )
                .filter(|(_, v)| !v.is_null())
                .collect();
        }
        let table: Map<String, Value> = table.into_iter().map(|(k, v)| (k.replace('-', "_"), v)).collect();
        serde_json::from_value(Value::Object(table))
            .map_err(|e| Error::config(format!("{origin}{}", one_line(&e.to_string()))))
    }

    /// A --config file (TOML or JSON, by its extension).
    pub fn read(path: &Path) -> Result<Self> {
        let text = wgnerf::io::read_regular_to_string(path, 1 << 20, "--config file")?;
        let origin = format!("{}: ", path.display());
        let mut s = match path.extension().and_then(|e| e.to_str()) {
            Some("json") => {
                let table = serde_json::from_str(&text)
                    .map_err(|e| Error::bad_file(path, one_line(&e.to_string())))?;
                Self::from_table(table, &origin)?
            }
            Some("toml") => Self::from_toml(&text, &origin)?,
            _ => return Err(Error::bad_file(path, "a --config file is .toml or .json")),
        };
        s.check(&origin)?;
        if let Some(d) = &s.data {
            s.data = Some(path.parent().unwrap_or(Path::new("")).join(d));
        }
        Ok(s)
    }

    /// TOML goes straight to the struct so that `nan` stays a NaN to refuse.
    fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let table: toml::Table = toml::from_str(text)
            .map_err(|e| Error::config(format!("{origin}{}", one_line(&e.to_string()))))?;
        let table: toml::Table = table.into_iter().map(|(k, v)| (k.replace('-', "_"), v)).collect();
        toml::Value::Table(table)
            .try_into()
            .map_err(|e| Error::config(format!("{origin}{}", one_line(&e.to_string()))))
    }

    fn preset(name: &str) -> Result<Self> {
        let (_, text) = PRESETS
            .iter()
            .find(|p| p.0 == name)
            .ok_or_else(|| Error::config(format!("--preset {name}: unknown")))?;
        Self::from_toml(text, &format!("--preset {name}: "))
    }
}

/// Refuses a run's config.json whose model holds a value that no setting applies and that
/// differs from a new run's default: read and silently dropped, it would train another model
/// than the file says. The scene cube and the count of training images (appearance embeddings,
/// pose corrections) are the data's, fitted anew, not settings.
fn refuse_unapplied(run: &Value, origin: &str) -> Result<()> {
    let name = run.pointer("/model/model").and_then(Value::as_str).unwrap_or("ngp");
    let default = match name {
        "seed" => ModelConfig::Seed(TrainConfig::default()),
        _ => ModelConfig::Ngp(NgpConfig::default()),
    };
    let default = serde_json::to_value(default).map_err(|e| Error::config(e.to_string()))?;
    let mut leaves = Vec::new();
    leaf_pointers(&run["model"], "/model".into(), &mut leaves);
    for ptr in leaves {
        let applied = ptr == "/model/cube"
            || ptr.starts_with("/model/cube/")
            || ptr == "/model/appearance_images"
            || SETTINGS.iter().any(|s| ptr == s.1 || ptr.starts_with(&format!("{}/", s.1)));
        // The default is the model's config alone: its pointers lack the "/model" prefix.
        let (value, default) = (run.pointer(&ptr), default.pointer(&ptr["/model".len()..]));
        if !applied && value != default {
            return Err(Error::config(format!(
                "{origin}{ptr} = {} is not a setting train applies (its default is {}); remove it",
                clip(&shown(value), 60),
                clip(&shown(default), 60)
            )));
        }
    }
    Ok(())
}

/// The JSON pointers of `v`'s leaves (objects walked, arrays and scalars as leaves).
fn leaf_pointers(v: &Value, at: String, out: &mut Vec<String>) {
    match v {
        Value::Object(m) => {
            for (k, v) in m {
                leaf_pointers(v, format!("{at}/{k}"), out);
            }
        }
        _ => out.push(at),
    }
}

/// Writes `given` into a config.json value; a setting of the other model is an error.
fn apply(run: &mut Value, given: &Map<String, Value>) -> Result<()> {
    let model = run.pointer("/model/model").and_then(Value::as_str).unwrap_or("ngp").to_string();
    for (key, value) in given {
        let (_, ptr, _, applies) =
            SETTINGS.iter().find(|s| s.0 == key).expect("every setting has a row in SETTINGS");
        let slot = run.pointer_mut(ptr).ok_or_else(|| {
            let other = if *applies == For::Seed { "seed" } else { "ngp" };
            Error::config(format!(
                "{} applies to --model {other}, this run's model is {model}",
                flag_name(key)
            ))
        })?;
        *slot = value.clone();
    }
    Ok(())
}

fn to_value(rc: &RunConfig) -> Value {
    serde_json::to_value(rc).expect("a run config serialises")
}

fn from_value(v: Value) -> Result<RunConfig> {
    serde_json::from_value(v).map_err(|e| Error::config(format!("settings: {e}")))
}

/// A dataset path as config.json keeps it: absolute, so the run works from anywhere.
fn canonical(p: &Path) -> PathBuf {
    // A path that does not resolve is left for the loader to report.
    p.canonicalize().unwrap_or_else(|_| p.to_path_buf())
}

/// How `train` ended when it did not fail.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    Finished,
    /// Stopped by this signal after checkpointing (resumable).
    Stopped(i32),
}

impl Outcome {
    /// 0, or 128 + the signal as shells report a process a signal ended.
    pub fn exit_code(self) -> ExitCode {
        match self {
            Outcome::Finished => ExitCode::SUCCESS,
            Outcome::Stopped(sig) => ExitCode::from((128 + sig) as u8),
        }
    }
}

/// `H:MM:SS`.
fn clock(seconds: f64) -> String {
    let s = seconds.max(0.0).round() as u64;
    format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}

/// Writes the log, pictures and checkpoints as the loop reports, and drives the progress bar.
struct RunObserver<'a> {
    run: &'a RunFolder,
    /// The depth range of the evaluation pictures.
    near_far: (f32, f32),
    schedule: &'a RunSchedule,
    bar: indicatif::ProgressBar,
    pending: Option<Value>,
    signals: &'a Signals,
    /// The step of the checkpoint on disk, if there is one.
    saved_at: Option<u32>,
    /// Whether periodic evaluations happen (the dataset has held-out views with images).
    evaluates: bool,
    session: Instant,
    /// Wall seconds of earlier sessions of the run.
    wall_before: f64,
    /// Where this session started: step and training seconds, for the ETA.
    start: (u32, f64),
    live: Option<&'a mut dyn LiveHook>,
}

impl RunObserver<'_> {
    fn flush(&mut self) -> Result<()> {
        if let Some(record) = self.pending.take() {
            self.run.append_log(&record)?;
        }
        Ok(())
    }

    fn wall(&self) -> f64 {
        self.wall_before + self.session.elapsed().as_secs_f64()
    }

    /// Seconds of training left, from this session's rate (evaluations excluded).
    fn eta(&self, step: u32, elapsed_s: f64) -> Option<f64> {
        let done = step.checked_sub(self.start.0).filter(|&d| d > 0)?;
        let rate = (elapsed_s - self.start.1) / done as f64;
        let by_steps = rate * self.schedule.steps.saturating_sub(step) as f64;
        Some(self.schedule.max_seconds.map_or(by_steps, |m| by_steps.min(m - elapsed_s)))
    }

    fn say(&self, line: String) {
        if self.bar.is_hidden() {
            eprintln!("{line}");
        } else {
            self.bar.println(line);
        }
    }

    /// Saves the trainer's state unless it is not finite: a diverged run keeps its last good
    /// checkpoint.
    fn save(&mut self, trainer: &mut Trainer) -> Result<()> {
        self.flush()?;
        let step = trainer.step_count();
        let ck = trainer.checkpoint()?;
        let state = &ck.state;
        if ![&state.params, &state.m, &state.v].iter().all(|b| b.iter().all(|x| x.is_finite())) {
            return Err(Error::config(format!(
                "step {step}: the parameters are not finite (training diverged); {} keeps the last good checkpoint{}",
                self.run.checkpoint_path().display(),
                self.saved_at.map_or(" (none yet)".into(), |s| format!(" (step {s})")),
            )));
        }
        self.run.save_checkpoint(&ck)?;
        self.saved_at = Some(step);
        self.run.plot()
    }
}

impl Observer for RunObserver<'_> {
    fn stepped(&mut self, step: u32) {
        self.bar.set_position(step as u64);
    }

    fn between_steps(&mut self, trainer: &mut Trainer) -> Result<std::time::Duration> {
        let (ask, paused) = match self.live.as_mut() {
            Some(live) => live.between_steps(trainer)?,
            None => (LiveAsk::Continue, std::time::Duration::ZERO),
        };
        if ask == LiveAsk::Save {
            self.save(trainer)?;
            self.say(format!("step {}: checkpoint saved (asked by the view)", trainer.step_count()));
        }
        Ok(paused)
    }

    fn should_stop(&mut self) -> bool {
        self.signals.received().is_some()
    }

    fn logged(&mut self, e: &LogEvent) -> Result<()> {
        self.flush()?;
        let eta = self.eta(e.step, e.elapsed_s).map_or("-".into(), clock);
        let per_ray = e.samples_per_ray.map_or(String::new(), |s| {
            format!(", {:.0} of {:.0} marched samples a ray kept", s.kept, s.marched)
        });
        let mut msg = format!(
            "loss {:.5}  batch {:.2} dB  {:.0} rays/s ({:.0} a step{per_ray})  eta {eta}",
            e.loss, e.train_psnr, e.rays_per_s, e.rays_per_step
        );
        let s = self.schedule;
        if self.evaluates && s.eval_every > 0 && e.step.is_multiple_of(s.eval_every) {
            msg.push_str("  (evaluating a held-out view)");
        }
        // Without a terminal the bar is hidden: print the log point instead.
        if self.bar.is_hidden() {
            eprintln!(
                "step {}/{} ({} elapsed): {msg}",
                e.step,
                s.steps,
                clock(self.session.elapsed().as_secs_f64())
            );
        }
        self.bar.set_message(msg);
        if let Some(live) = self.live.as_mut() {
            live.logged(e);
        }
        let mut record = serde_json::to_value(e).map_err(|e| Error::config(e.to_string()))?;
        if let Value::Object(m) = &mut record {
            m.insert("wall_s".into(), json!(self.wall()));
        }
        self.pending = Some(record);
        Ok(())
    }

    fn evaluated(&mut self, e: &EvalEvent<'_>) -> Result<()> {
        if let Some(Value::Object(m)) = &mut self.pending {
            m.insert("val_psnr".into(), score_json(e.psnr));
            m.insert("val_view".into(), json!(e.view.name));
        }
        self.flush()?;
        let pred = picture::rgb_image(e.rendered)?;
        let depth = picture::depth_image(e.rendered, self.near_far.0, self.near_far.1)?;
        let mut panels = vec![pred];
        if let Some(img) = &e.view.image {
            panels.push(picture::target_image(img, e.rendered.background)?);
        }
        panels.push(depth);
        let refs: Vec<&picture::Rgb> = panels.iter().collect();
        let panel = picture::enlarge(&picture::side_by_side(&refs), 256);
        picture::save(&panel, &self.run.own(&format!("eval_{:06}.png", e.step))?)?;
        self.say(format!("step {}: {} {:.2} dB (held out)", e.step, e.view.name, e.psnr));
        if let Some(live) = self.live.as_mut() {
            live.evaluated(e.step, e.psnr);
        }
        Ok(())
    }

    fn checkpoint(&mut self, _step: u32, _trainer: &mut Trainer) -> Result<()> {
        // Checkpoints follow --save-every (see `run`); a log point waiting for its
        // evaluation is complete by now.
        self.flush()
    }
}

impl TrainArgs {
    /// The process's arguments, parsed by the command whose --help shows the library's
    /// defaults ([`with_defaults`]); exits on a bad flag as [`crate::matches`] does.
    pub fn from_env() -> Self {
        let matches = crate::matches(with_defaults(<Self as clap::CommandFactory>::command()));
        <Self as clap::FromArgMatches>::from_arg_matches(&matches).unwrap_or_else(|e| e.exit())
    }

    /// The data the flags or the --config file name (parts not given are None).
    fn data_given(&self, file: Option<&Settings>) -> Result<(Option<PathBuf>, Option<Format>)> {
        let path = self.data.data.clone().or_else(|| file.and_then(|f| f.data.clone()));
        let format = self.data.format.clone().or_else(|| file.and_then(|f| f.format.clone()));
        Ok((path.as_deref().map(canonical), format.as_deref().map(str::parse).transpose()?))
    }

    /// A new run's configuration: near and far (seed) or the scene cube (ngp) from the
    /// dataset unless given.
    fn new_run(
        &self,
        data: DataSource,
        given: &Map<String, Value>,
        ctx: &wgnerf::gpu::GpuContext,
    ) -> Result<(RunConfig, wgnerf::dataset::Dataset)> {
        let mut data = data;
        let default = DataSource::new(None, None);
        if data.is_builtin() {
            // The built-in scene is drawn at its own size and split: these would be ignored.
            // A run's own config.json carries them at their defaults.
            let defaults = [("downscale", default.downscale), ("holdout_every", default.holdout_every)];
            let given_key = defaults
                .into_iter()
                .find(|(k, v)| given.get(*k).is_some_and(|g| g.as_u64() != Some(*v as u64)))
                .map(|(k, _)| k);
            if let Some(flag) = given_key.map(flag_name).or(data.format.map(|_| "--format".to_string())) {
                return Err(Error::config(format!(
                    "{flag} applies to a dataset folder: pass --data DIR, or leave it out for the built-in scene"
                )));
            }
        }
        // The split is the data's: it is chosen before loading, the rest of `given` after.
        if let Some(n) = given.get("holdout_every").and_then(Value::as_u64) {
            data.holdout_every = n as u32;
        }
        if let Some(n) = given.get("downscale").and_then(Value::as_u64) {
            data.downscale = n.try_into().unwrap_or(u32::MAX);
        }
        // Images too large for the GPU train smaller, unless a --downscale was chosen; too
        // many are refused before any is decoded.
        let fitted = !given.contains_key("downscale");
        let budget = wgnerf::dataset::ImageBudget {
            bytes: if fitted { wgnerf::dataset::IMAGE_MEMORY_BUDGET } else { u64::MAX },
            max_side: if fitted { ctx.limits.max_texture_dimension_2d } else { u32::MAX },
            max_images: ctx.limits.max_texture_array_layers,
        };
        // As on the built-in scene, the default (a run's own config.json) passes; the layout
        // is told before any image is decoded.
        let holdout =
            given.get("holdout_every").and_then(Value::as_u64).filter(|&n| n != default.holdout_every as u64);
        if let (Some(n), Some(path)) = (holdout, &data.path) {
            if wgnerf::dataset::splits_itself(path, data.format)? {
                return Err(Error::config(format!(
                    "--holdout-every {n}: {} splits its views itself (its own val split); the flag applies to one transforms.json or a COLMAP capture",
                    path.display()
                )));
            }
        }
        let mut dataset = data.load_within(Some(budget))?;
        dataset.require_training()?;
        data.downscale = dataset.downscale;
        let kind = given.get("model").and_then(Value::as_str).unwrap_or("ngp");
        let (mut model, s) = training::defaults(kind, data.is_builtin(), &ctx.adapter)?;
        match &mut model {
            ModelConfig::Seed(c) => {
                c.near = dataset.near;
                c.far = dataset.far;
            }
            // The cube depends on whether space is contracted: chosen before the fit, by the
            // flag, else by the data and where the cameras look.
            ModelConfig::Ngp(c) => {
                let contract = match given.get("contract").and_then(Value::as_bool) {
                    Some(contract) => contract,
                    None => {
                        let why = if dataset.unbounded {
                            Some("the scene goes on beyond its box (a COLMAP capture's sparse points)")
                        } else if !wgnerf::camera::look_inward(&dataset.training_views().0) {
                            Some("the training cameras do not all look inward at one object")
                        } else {
                            None
                        };
                        if let Some(why) = why {
                            dataset.warnings.push(format!(
                                "{why}: modelling all of space (--contract; --contract false keeps the scene box)"
                            ));
                        }
                        why.is_some()
                    }
                };
                c.fit_to_contracting(&dataset, contract)?
            }
        }
        let base = RunConfig {
            data,
            model,
            schedule: RunSchedule { max_seconds: None, ..RunSchedule::of(&s) },
            wgnerf_version: env!("CARGO_PKG_VERSION").into(),
        };
        let mut v = to_value(&base);
        apply(&mut v, given)?;
        let mut rc = from_value(v)?;
        if !given.contains_key("save_every") {
            // As RunSchedule::of has it, for an eval_every the settings changed.
            rc.schedule.save_every = rc.schedule.eval_every;
        }
        // After the settings: the levels follow the finest resolution a flag may have set.
        if let (ModelConfig::Ngp(c), false) = (&mut rc.model, given.contains_key("hash_levels")) {
            c.grid.levels = c.grid.levels_for_spacing();
        }
        Ok((rc, dataset))
    }

    /// The run in --out with the schedule the settings change; refuses any other setting that
    /// differs from the run's, naming both values.
    fn resumed_run(
        &self,
        run: &RunFolder,
        given: &Map<String, Value>,
        data: (Option<PathBuf>, Option<Format>),
    ) -> Result<(RunConfig, Checkpoint)> {
        if !run.path("config.json").is_file() {
            return Err(Error::config(format!(
                "--resume: {} holds no run (no config.json); start one without --resume",
                run.dir.display()
            )));
        }
        refuse_clashes(run)?;
        let before = RunFolder::read_config(&run.dir)?;
        if let Some(m) = given.get("model").and_then(Value::as_str).filter(|&m| m != before.model.name()) {
            return Err(Error::config(format!(
                "--resume keeps the run's settings: --model {m} (the run's: {}); drop it or train a new run",
                before.model.name()
            )));
        }
        let mut v = to_value(&before);
        apply(&mut v, given)?;
        let mut rc = from_value(v)?;
        // Both sides typed: a flag's f32 compares as the run's f32 does.
        let (v, old) = (to_value(&rc), to_value(&before));
        let differ: Vec<String> = SETTINGS
            .iter()
            .filter(|(key, ptr, on, _)| {
                *on == OnResume::Keep && given.contains_key(*key) && v.pointer(ptr) != old.pointer(ptr)
            })
            .map(|(key, ptr, _, _)| {
                format!(
                    "{} {} (the run's: {})",
                    flag_name(key),
                    shown(v.pointer(ptr)),
                    shown(old.pointer(ptr))
                )
            })
            .collect();
        if !differ.is_empty() {
            return Err(Error::config(format!(
                "--resume keeps the run's settings: {}; drop them or train a new run",
                differ.join(", ")
            )));
        }
        let (path, format) = data;
        let old_path = before.data.path.as_deref().map(canonical);
        if !self.data_changed {
            if let Some(p) = path.as_ref().filter(|&p| Some(p) != old_path.as_ref()) {
                let was = old_path.map_or("the built-in scene".into(), |p| p.display().to_string());
                return Err(Error::config(format!(
                    "--data {} is not the run's dataset ({was}); add --data-changed to resume on it",
                    p.display()
                )));
            }
            if let Some(f) = format.filter(|&f| Some(f) != before.data.format) {
                let was = before.data.format.map_or("detected".into(), |f| format!("{f:?}").to_lowercase());
                return Err(Error::config(format!(
                    "--format {} is not the run's layout ({was}); add --data-changed to resume with it",
                    format!("{f:?}").to_lowercase()
                )));
            }
        }
        if let Some(p) = path {
            rc.data.path = Some(p);
        }
        if format.is_some() {
            rc.data.format = format;
        }
        let never_saved = !run.own_files()?.iter().any(|f| f == wgnerf::checkpoint::FILE_NAME);
        if !run.checkpoint_path().exists() && never_saved {
            // Stopped before its first checkpoint (a second Ctrl-C, a kill): its config is all
            // there is, so it starts again from step 0. (The manifest lists the checkpoint
            // before its first write: one it lists but that is gone was moved or deleted.)
            eprintln!(
                "{} stopped before its first checkpoint: starting it again at step 0",
                run.dir.display()
            );
            let state = rc.model.initial_state()?;
            return Ok((rc.clone(), Checkpoint { model: rc.model, state, occupancy: None, seconds: None }));
        }
        if !run.checkpoint_path().exists() {
            return Err(Error::bad_file(
                run.checkpoint_path(),
                "the run wrote it, and it is gone (moved or deleted): put it back, or start again with --overwrite",
            ));
        }
        let ck = Checkpoint::load(&run.checkpoint_path())?;
        if ck.model != rc.model {
            return Err(Error::bad_file(
                run.checkpoint_path(),
                "checkpoint does not belong to this run's config.json",
            ));
        }
        eprintln!("resuming {} at step {}", run.dir.display(), ck.state.step);
        if ck.state.step >= rc.schedule.steps {
            eprintln!(
                "the run is at step {}, its --steps {}: no step to train (raise --steps to go on)",
                ck.state.step, rc.schedule.steps
            );
        }
        Ok((rc, ck))
    }
}

/// Refuses a run folder holding files of a run file's name (`eval_000030.png`) that no run of
/// it wrote: training, new or resumed, would overwrite them.
fn refuse_clashes(run: &RunFolder) -> Result<()> {
    let clashing: Vec<String> = run.foreign_files()?.into_iter().filter(|n| is_run_file_name(n)).collect();
    if clashing.is_empty() {
        return Ok(());
    }
    Err(Error::config(format!(
        "{} holds files no wgnerf run of it wrote, which a run would overwrite ({}): move them or choose another --out",
        run.dir.display(),
        clashing.iter().take(5).map(String::as_str).collect::<Vec<_>>().join(", ")
    )))
}

/// A new run needs a folder without another run (unless --overwrite) and without foreign
/// files it would overwrite.
fn check_new_run_folder(run: &RunFolder, overwrite: bool) -> Result<()> {
    let dir = run.dir.display();
    if run.holds_run()? && !overwrite {
        return Err(Error::config(format!(
            "{dir} already holds a run: continue it with --resume, or start over there with --overwrite"
        )));
    }
    refuse_clashes(run)?;
    let foreign = run.foreign_files()?;
    let list = |names: &[&String]| names.iter().take(5).map(|n| n.as_str()).collect::<Vec<_>>().join(", ");
    if !foreign.is_empty() && !overwrite {
        return Err(Error::config(format!(
            "{dir} holds files no wgnerf run wrote ({}): choose an empty or new --out, or add --overwrite to train beside them (they are kept)",
            list(&foreign.iter().collect::<Vec<_>>())
        )));
    }
    Ok(())
}

pub fn run(args: TrainArgs) -> Result<Outcome> {
    #[cfg(feature = "view")]
    if args.view && !args.gpu.list_adapters {
        return crate::view::live::run(args);
    }
    run_on(args, None, None)
}

/// `run` on the device `ctx` (else the one --adapter names), watched by `live`.
pub fn run_on(
    args: TrainArgs,
    ctx: Option<Arc<GpuContext>>,
    live: Option<&mut dyn LiveHook>,
) -> Result<Outcome> {
    let signals = Signals::install("the run folder keeps its last checkpoint; continue with --resume")?;
    let out = args.out.clone();
    let own = &[crate::run_folder::LOCK, crate::run_folder::MANIFEST];
    crate::in_out_folder(&out, own, &signals, || train(args, ctx, live, &signals))
}

fn train(
    args: TrainArgs,
    ctx: Option<Arc<GpuContext>>,
    mut live: Option<&mut dyn LiveHook>,
    signals: &Signals,
) -> Result<Outcome> {
    if args.gpu.handle_list() {
        return Ok(Outcome::Finished);
    }
    args.settings.check("")?;
    let file = args.config.as_deref().map(Settings::read).transpose()?;
    let preset = args.preset.as_deref().map(Settings::preset).transpose()?;
    let mut given = Map::new();
    for layer in [preset.as_ref(), file.as_ref(), Some(&args.settings)].into_iter().flatten() {
        given.extend(layer.given()?);
    }
    let data = args.data_given(file.as_ref())?;

    let run = RunFolder::create(&args.out)?;
    let _lock = run.lock()?;
    let ctx = match ctx {
        Some(ctx) => ctx,
        None => args.gpu.open()?,
    };
    let (run_config, resumed, dataset) = if args.resume {
        let (rc, ck) = args.resumed_run(&run, &given, data)?;
        let dataset = rc.data.load()?;
        dataset.require_training()?;
        (rc, Some(ck), dataset)
    } else {
        check_new_run_folder(&run, args.overwrite)?;
        let (rc, dataset) = args.new_run(DataSource::new(data.0, data.1), &given, &ctx)?;
        (rc, None, dataset)
    };
    for w in &dataset.warnings {
        eprintln!("warning: {w}");
    }
    run_config.model.validate()?;
    let near_far = match &run_config.model {
        ModelConfig::Seed(c) => (c.near, c.far),
        ModelConfig::Ngp(_) => (dataset.near, dataset.far),
    };
    eprintln!(
        "{} model; {} training views, {} held-out; depth {} to {} ({})",
        run_config.model.name(),
        dataset.train.len(),
        dataset.val.len(),
        near_far.0,
        near_far.1,
        dataset.bounds_from
    );
    let resuming = resumed.is_some();
    let (mut trainer, resumed_seconds) = match &resumed {
        Some(ck) => (Trainer::resume(ctx.clone(), ck, &dataset)?, ck.seconds),
        // The settings are fitted to the data already: `new` takes them as they are.
        None => (Trainer::new(ctx.clone(), run_config.model.clone(), &dataset)?, None),
    };
    let start_step = trainer.step_count();
    if let Some(live) = live.as_mut() {
        live.started(&dataset, &run.dir, &run_config.model);
    }
    if let Some(sig) = signals.received() {
        eprintln!("{} before training started: {} is as it was", signals::name(sig), run.dir.display());
        return Ok(Outcome::Stopped(sig));
    }
    // The folder changes only once the run has all it needs: a failed start leaves it as it was.
    let log = if resuming {
        // Records past the checkpoint are redone.
        run.truncate_log(start_step)?
    } else {
        run.clear()?;
        Vec::new()
    };
    run.write_config(&run_config)?;
    let last = |key: &str| log.last().and_then(|r| r.get(key)?.as_f64()).unwrap_or(0.0);
    // Checkpoints before the count of seconds have the log's.
    let mut elapsed = resumed_seconds.unwrap_or_else(|| last("elapsed_s"));
    if trainer.set_seconds(elapsed).is_err() {
        // Only an edited log holds one (a checkpoint's is checked); the folder is already
        // the resumed run's, so it is told and not fatal.
        eprintln!("warning: log.jsonl: elapsed_s {elapsed} is not a time: --max-seconds counts from 0");
        elapsed = 0.0;
    }
    let s = &run_config.schedule;
    let bar = progress_bar(s.steps as u64, "{elapsed_precise} [{bar:30}] step {pos}/{len} {msg}");
    bar.set_position(start_step as u64);
    let mut observer = RunObserver {
        run: &run,
        near_far,
        schedule: s,
        bar: bar.clone(),
        pending: None,
        signals,
        saved_at: (resuming && run.checkpoint_path().exists()).then_some(start_step),
        evaluates: dataset.val.iter().any(|v| v.image.is_some()),
        session: Instant::now(),
        wall_before: last("wall_s"),
        start: (start_step, elapsed),
        live: live.map(|l| l as &mut dyn LiveHook),
    };
    // The loop runs from checkpoint to checkpoint: the library checkpoints with its
    // evaluations, --save-every may differ.
    let mut train_psnr = None;
    let mut timed_out = false;
    while trainer.step_count() < s.steps && signals.received().is_none() && !timed_out {
        let step = trainer.step_count();
        let end = step.checked_div(s.save_every).map_or(s.steps, |k| (k + 1).saturating_mul(s.save_every));
        let mut schedule = Schedule::steps(end.min(s.steps));
        schedule.eval_every = s.eval_every;
        schedule.log_every = s.log_every;
        schedule.final_eval = false;
        schedule.max_seconds = s.max_seconds;
        let summary = trainer.run(&schedule, &dataset.val, &mut observer)?;
        elapsed = summary.seconds;
        train_psnr = summary.train_psnr.or(train_psnr);
        timed_out = summary.timed_out || s.max_seconds.is_some_and(|m| elapsed >= m);
        observer.save(&mut trainer)?;
    }
    if let Some(sig) = signals.received() {
        bar.finish_and_clear();
        println!(
            "{} at step {}: checkpointed; continue with --resume --out {}",
            signals::name(sig),
            trainer.step_count(),
            run.dir.display()
        );
        return Ok(Outcome::Stopped(sig));
    }
    if timed_out {
        observer.say(format!(
            "--max-seconds {}: stopping at step {}",
            s.max_seconds.unwrap_or(0.0),
            trainer.step_count()
        ));
    }
    let cameras = camera_refinement(&mut trainer, &run_config.model)?;
    if let Some(c) = &cameras {
        observer.say(format!(
            "camera refinement: the {} training cameras turned by {:.3}° (median; at most {:.3}°) and moved {:.2}% of the scene cube (median; at most {:.2}%)",
            c.cameras,
            c.median_degrees,
            c.max_degrees,
            100.0 * c.median_shift,
            100.0 * c.max_shift
        ));
    }
    let held_out: Vec<_> = dataset.val.iter().filter(|v| v.image.is_some()).cloned().collect();
    let (eval_scale, val_views) = if args.no_final_eval || held_out.is_empty() {
        (None, Vec::new())
    } else {
        let hidden = bar.is_hidden();
        let say = |msg: String| {
            if hidden {
                eprintln!("{msg}");
            }
            bar.set_message(msg);
        };
        say(format!("final evaluation: scoring {} held-out views", held_out.len()));
        // Told between tiles too: a signal ends a long view at once (the checkpoint is saved).
        let mut told = 0;
        let (scale, scores) = trainer.final_evaluation(&held_out, s.max_seconds, &mut |done, total| {
            signals.exit_if_received();
            if done > told {
                told = done;
                say(format!("final evaluation: {done}/{total} held-out views"));
            }
            std::ops::ControlFlow::Continue(())
        })?;
        if scale < 1.0 {
            observer.say(format!(
                "final evaluation at {scale} of each side, to stay within {:.0}% of --max-seconds (at least {} s)",
                training::FINAL_EVAL_SHARE * 100.0,
                training::FINAL_EVAL_MIN_SECONDS
            ));
        }
        (Some(scale), scores)
    };
    bar.finish_and_clear();
    let val_psnr =
        (!val_views.is_empty()).then(|| val_views.iter().map(|v| v.1).sum::<f64>() / val_views.len() as f64);
    let train_psnr = train_psnr.or_else(|| run.read_log().ok()?.last()?.get("train_psnr")?.as_f64());
    let step = trainer.step_count();
    write_json(
        &run.own("summary.json")?,
        &json!({
            "step": step,
            "train_psnr": train_psnr,
            "val_psnr": val_psnr.map(score_json),
            "seconds": elapsed,
            "wall_seconds": observer.wall(),
            "timed_out": timed_out,
            "val_views": val_views.iter().map(|(n, p)| json!([n, score_json(*p)])).collect::<Vec<_>>(),
            "eval_scale": eval_scale,
            "camera_corrections": cameras.map(|c| json!({
                "cameras": c.cameras,
                "median_degrees": c.median_degrees,
                "max_degrees": c.max_degrees,
                "median_shift_in_cube_sides": c.median_shift,
                "max_shift_in_cube_sides": c.max_shift,
            })),
            "scored_on": "each held-out image composited on the render's background",
            "background": run_config.model.background(),
            "adapter": ctx.adapter,
            "command": std::env::args_os().map(|a| a.to_string_lossy().into_owned()).collect::<Vec<_>>(),
        }),
    )?;
    println!(
        "step {step}: batch {} dB, held-out {} dB over {} views, {:.1} s of training -> {}",
        train_psnr.map_or("-".into(), |p| format!("{p:.2}")),
        val_psnr.map_or("-".into(), |p| format!("{p:.2}")),
        val_views.len(),
        elapsed,
        run.dir.display()
    );
    let broken: Vec<&str> = val_views.iter().filter(|v| v.1.is_nan()).map(|v| &*v.0).collect();
    if !broken.is_empty() {
        return Err(Error::config(format!(
            "held-out PSNR is NaN (the render holds non-finite values) for {}; see {}",
            broken.join(", "),
            run.dir.join("summary.json").display()
        )));
    }
    Ok(Outcome::Finished)
}

/// How far camera refinement moved the training cameras: medians and maxima.
struct CameraMoves {
    cameras: usize,
    median_degrees: f64,
    max_degrees: f64,
    median_shift: f64,
    max_shift: f64,
}

/// The training cameras' learned corrections, for a model with camera refinement.
fn camera_refinement(trainer: &mut Trainer, model: &ModelConfig) -> Result<Option<CameraMoves>> {
    if !matches!(model, ModelConfig::Ngp(c) if c.camera_lr > 0.0) {
        return Ok(None);
    }
    let ck = trainer.checkpoint()?;
    let moves = ck.model.camera_corrections(&ck.state.params)?;
    if moves.is_empty() {
        return Ok(None);
    }
    let stats = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        (v[v.len() / 2], v[v.len() - 1])
    };
    let (median_degrees, max_degrees) = stats(moves.iter().map(|m| m.degrees()).collect());
    let (median_shift, max_shift) = stats(moves.iter().map(|m| m.shift).collect());
    Ok(Some(CameraMoves { cameras: moves.len(), median_degrees, max_degrees, median_shift, max_shift }))
}

/// A PSNR for JSON: JSON has no NaN or infinity (serde_json writes them as `null`, which
/// reads as "not scored"), so those are written as the strings "NaN", "inf".
fn score_json(p: f64) -> Value {
    if p.is_finite() {
        json!(p)
    } else {
        json!(p.to_string())
    }
}

#[cfg(test)]
mod tests {
    use clap::{Args, Command};

    use super::*;

    #[test]
    fn non_finite_scores_stay_visible_in_json() {
        assert_eq!(score_json(f64::NAN), json!("NaN"));
        assert_eq!(score_json(f64::INFINITY), json!("inf"));
        assert_eq!(score_json(31.5), json!(31.5));
    }

    #[test]
    fn every_setting_has_a_place_in_config_json() {
        let run = |model| {
            to_value(&RunConfig {
                data: DataSource::new(None, None),
                model,
                schedule: RunSchedule {
                    steps: 1,
                    eval_every: 1,
                    save_every: 1,
                    log_every: 1,
                    max_seconds: None,
                },
                wgnerf_version: String::new(),
            })
        };
        let seed = run(ModelConfig::Seed(TrainConfig::default()));
        let ngp = run(ModelConfig::Ngp(NgpConfig::default()));
        let args = Settings::augment_args(Command::new("t"));
        let ids: Vec<&str> = args.get_arguments().map(|a| a.get_id().as_str()).collect();
        for id in &ids {
            let row = SETTINGS.iter().find(|s| s.0 == *id).unwrap_or_else(|| panic!("{id} has no row"));
            for (rc, model) in [(&seed, For::Seed), (&ngp, For::Ngp)] {
                let has = rc.pointer(row.1).is_some();
                assert_eq!(has, row.3 == For::Both || row.3 == model, "{} in the {model:?} config", row.1);
            }
        }
        assert_eq!(ids.len(), SETTINGS.len(), "a row without a flag");
    }

    /// The defaults and ranges the help states in its own words (they depend on the data, or
    /// are checked by `validate`) are the library's.
    #[test]
    fn help_states_the_librarys_defaults_and_ranges() {
        let args = Settings::augment_args(Command::new("t"));
        use wgnerf::estimator::{MAX_FINEST_RESOLUTION, MIN_FOOTPRINT_STEPS, STEPS_PER_DIAGONAL};
        use wgnerf::models::ngp::{CAPTURE_DISTORTION_LOSS, CAPTURE_MIN_ALPHA, MAX_SUPERSAMPLE};
        let ngp = wgnerf::kernels::hash_grid::HashGridConfig::default();
        for (id, want) in [
            ("distortion_loss", format!("[{CAPTURE_DISTORTION_LOSS} where")),
            ("min_alpha", format!("[{CAPTURE_MIN_ALPHA} with --contract")),
            ("supersample", format!("1 to {MAX_SUPERSAMPLE}:")),
            ("appearance", format!("at most {}", wgnerf::kernels::appearance::MAX_WIDTH)),
            ("hash_finest_res", format!("at most {MAX_FINEST_RESOLUTION}]")),
            (
                "hash_levels",
                format!("{} for {} to {}]", ngp.levels, ngp.base_resolution, ngp.finest_resolution),
            ),
            ("steps_per_diagonal", format!("{MIN_FOOTPRINT_STEPS} to {STEPS_PER_DIAGONAL}, and")),
            ("steps_per_diagonal", format!("(but {MIN_FOOTPRINT_STEPS})")),
        ] {
            let arg = args.get_arguments().find(|a| a.get_id() == id).unwrap();
            let help = arg.get_help().unwrap().to_string();
            assert!(help.contains(&want), "{id}: {help}");
        }
    }

    /// Presets written out in TOML restate the library's defaults and are checked against
    /// them: the seed preset is the seed model's dataset defaults over the built-in scene's
    /// (whose own are smaller), the quality preset the ngp model's GPU ones.
    #[test]
    fn presets_restate_the_librarys_defaults() {
        let cpu = wgnerf::gpu::AdapterSummary { device_type: "Cpu".into(), ..Default::default() };
        let (builtin, builtin_schedule) = training::defaults("seed", true, &cpu).unwrap();
        let (want, want_schedule) = training::defaults("seed", false, &cpu).unwrap();
        let schedule = RunSchedule::of;
        let run = |model, s| RunConfig {
            data: DataSource::new(None, None),
            model,
            schedule: s,
            wgnerf_version: String::new(),
        };
        let mut v = to_value(&run(builtin.clone(), schedule(&builtin_schedule)));
        apply(&mut v, &Settings::preset("seed").unwrap().given().unwrap()).unwrap();
        let got = from_value(v).unwrap();
        let (ModelConfig::Seed(mut want), ModelConfig::Seed(b)) = (want, builtin) else {
            panic!("seed models")
        };
        // Near and far stay the scene's.
        (want.near, want.far) = (b.near, b.far);
        let json = |m: &ModelConfig| serde_json::to_value(m).unwrap();
        assert_eq!(json(&got.model), json(&ModelConfig::Seed(want)));
        let (g, w) = (&got.schedule, schedule(&want_schedule));
        // (save_every follows eval_every where a run gives none, as for the built-in scene.)
        assert_eq!((g.steps, g.eval_every, g.log_every), (w.steps, w.eval_every, w.log_every));

        // The quality preset is the ngp model's steps and GPU samples a step, on any adapter.
        let gpu = wgnerf::gpu::AdapterSummary { device_type: "DiscreteGpu".into(), ..Default::default() };
        let (on_gpu, gpu_schedule) = training::defaults("ngp", false, &gpu).unwrap();
        let (on_cpu, cpu_schedule) = training::defaults("ngp", false, &cpu).unwrap();
        let mut v = to_value(&run(on_cpu, schedule(&cpu_schedule)));
        apply(&mut v, &Settings::preset("quality").unwrap().given().unwrap()).unwrap();
        let got = from_value(v).unwrap();
        let (ModelConfig::Ngp(got_model), ModelConfig::Ngp(want)) = (&got.model, on_gpu) else {
            panic!("ngp")
        };
        assert_eq!(
            (got_model.samples_per_step, got.schedule.steps),
            (want.samples_per_step, gpu_schedule.steps)
        );
    }

    #[test]
    fn presets_are_valid() {
        for (name, _) in PRESETS {
            let s = Settings::preset(name).unwrap();
            s.check("").unwrap();
            let model = if name == &"seed" {
                ModelConfig::Seed(TrainConfig::default())
            } else {
                let mut c = NgpConfig::default();
                c.cube = Some(wgnerf::models::ngp::SceneCube { lo: [-1.0; 3], size: 2.0 });
                ModelConfig::Ngp(c)
            };
            let mut v = to_value(&RunConfig {
                data: DataSource::new(None, None),
                model,
                schedule: RunSchedule {
                    steps: 1,
                    eval_every: 1,
                    save_every: 1,
                    log_every: 1,
                    max_seconds: None,
                },
                wgnerf_version: String::new(),
            });
            apply(&mut v, &s.given().unwrap()).unwrap();
            from_value(v).unwrap().model.validate().unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }
}
