//! The occupancy-grid estimator (instant-ngp's): the scene cube, the visibility mask, and
//! `OccupancyGrid`, which owns the grid's buffers, decides when to update and records the
//! update and the ray marching into packed samples (`shaders/occupancy.wgsl`,
//! `shaders/march.wgsl`).

use glam::DVec3;

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::gpu::GpuContext;
use crate::kernels::dispatch_args::DispatchArgs;
use crate::kernels::march::{March, MarchBuffers, MarchGpu};
use crate::kernels::occupancy::{
    Activation, FieldLayoutGpu, Occupancy, OccupancyBuffers, OccupancyGpu, GROUP,
};

/// Steps between grid updates.
pub const UPDATE_EVERY: u32 = 16;
/// Steps during which every cell is evaluated at each update.
pub const WARMUP_STEPS: u32 = 256;
/// Default march steps along the cube's diagonal.
pub const STEPS_PER_DIAGONAL: u32 = 1024;
/// The fewest march steps along the diagonal the footprint rule gives.
pub const MIN_FOOTPRINT_STEPS: u32 = 256;
/// The occupancy grid's cells per side: powers of two in this range.
pub const OCCUPANCY_RES: std::ops::RangeInclusive<u32> = 16..=256;
/// Default cap of samples per ray.
pub const DEFAULT_MAX_SAMPLES_PER_RAY: u32 = 1024;
/// The grid measures a cell's density as its optical thickness over this fraction of the
/// cube's diagonal, whatever the march step: instant-ngp's (`NERF_STEPS`), so that its
/// threshold means what it does there. Taken over the fitted step instead (256 a diagonal on
/// the fox), it let cells 4 times fainter count as occupied: half of the fox's grid after a
/// 600-s lavapipe run, whose steps held 192 rays; 512 with this rule and the capture
/// distortion loss (see bench/RESULTS.md).
pub const THICKNESS_STEPS: u32 = 1024;

/// The scene's bounding cube in world coordinates; unit coordinates are `(x - lo) / size`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SceneCube {
    /// The corner of least x, y and z, world units.
    pub lo: [f32; 3],
    /// The side, world units.
    pub size: f32,
}

/// Free space the cube around a data's box leaves on each side, as a fraction of the box's
/// largest side. Boxes are tight (NSVF's `bbox.txt` ends where Lego's base plate does), and a
/// surface on a face of the cube is marched only from inside it: Lego's plate lost its end
/// faces, and its val views about 4 dB at 540 s.
pub const BOX_MARGIN: f64 = 0.05;

impl SceneCube {
    /// The scene cube for a new run: around the data's box with `BOX_MARGIN`, else the one the
    /// cameras look at.
    pub fn for_data(scene_box: Option<crate::dataset::Aabb>, cameras: &[Camera]) -> Result<SceneCube> {
        match scene_box {
            Some(b) => {
                let pad = (0..3).map(|a| b.hi[a] - b.lo[a]).fold(0.0, f64::max) * BOX_MARGIN;
                Ok(SceneCube::around(b.lo.map(|v| v - pad), b.hi.map(|v| v + pad)))
            }
            None => SceneCube::from_cameras(cameras),
        }
    }

    /// The cube with the box's centre and its largest side.
    pub fn around(aabb_lo: [f64; 3], aabb_hi: [f64; 3]) -> SceneCube {
        let (lo, hi) = (DVec3::from(aabb_lo), DVec3::from(aabb_hi));
        let size = (hi - lo).max_element();
        let c = (lo + hi) * 0.5;
        SceneCube { lo: (c - DVec3::splat(size * 0.5)).as_vec3().to_array(), size: size as f32 }
    }

    /// For object-centric captures without a box: centred on the least-squares point nearest
    /// all optical axes, with side 2 max_i(D_i tan θ_i), D_i camera i's distance to that point
    /// and θ_i its larger half field of view — the extent any camera sees at the centre's
    /// depth. Cameras whose axes are all parallel have no such point: an error.
    pub fn from_cameras(cams: &[Camera]) -> Result<SceneCube> {
        let centre = crate::camera::nearest_to_axes(cams).ok_or_else(|| {
            Error::Config("the cameras' optical axes do not meet near one point: give the scene a box".into())
        })?;
        let half = cams
            .iter()
            .map(|c| {
                let tan = (c.width as f64 / (2.0 * c.fx)).max(c.height as f64 / (2.0 * c.fy));
                (c.origin() - centre).length() * tan
            })
            .fold(0.0, f64::max);
        Ok(SceneCube { lo: (centre - DVec3::splat(half)).as_vec3().to_array(), size: (2.0 * half) as f32 })
    }

    /// `crop`'s corners in unit coordinates, for the march's crop.
    pub fn crop_to_unit(&self, crop: &crate::dataset::Aabb) -> ([f32; 3], [f32; 3]) {
        (self.to_unit(crop.lo).map(|v| v as f32), self.to_unit(crop.hi).map(|v| v as f32))
    }

    /// World point `x` in unit coordinates of the cube (0 to 1 inside it).
    pub fn to_unit(&self, x: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|a| (x[a] - self.lo[a] as f64) / self.size as f64)
    }

    /// The march step for `steps_per_diagonal` steps along the diagonal, world units.
    pub fn dt(&self, steps_per_diagonal: u32) -> f32 {
        (self.diagonal() / steps_per_diagonal as f64) as f32
    }

    /// The cube's diagonal.
    pub fn diagonal(&self) -> f64 {
        3f64.sqrt() * self.size as f64
    }

    /// Pixels the cube's side spans at its centre in the median of `cams` (None without a
    /// finite one).
    fn pixels_across(&self, cams: &[Camera]) -> Option<f64> {
        let centre = DVec3::from(self.lo.map(|v| v as f64)) + DVec3::splat(self.size as f64 * 0.5);
        let mut pixels: Vec<f64> = cams
            .iter()
            .map(|c| c.fx.max(c.fy) * self.size as f64 / (c.origin() - centre).length().max(1e-9))
            .filter(|p| p.is_finite())
            .collect();
        pixels.sort_by(f64::total_cmp);
        pixels.get(pixels.len() / 2).copied()
    }

    /// Steps along the diagonal that put two samples in each pixel's footprint at the cube's
    /// centre for the median of `cams` (a multiple of 64 in [`MIN_FOOTPRINT_STEPS`,
    /// `STEPS_PER_DIAGONAL`]):
    /// finer steps cost samples without adding detail the images hold, so low-resolution
    /// captures train on more rays a step.
    pub fn footprint_steps(&self, cams: &[Camera]) -> u32 {
        let Some(pixels) = self.pixels_across(cams) else {
            return STEPS_PER_DIAGONAL;
        };
        let steps = (2.0 * 3f64.sqrt() * pixels).ceil().min(STEPS_PER_DIAGONAL as f64) as u32;
        steps.next_multiple_of(64).clamp(MIN_FOOTPRINT_STEPS, STEPS_PER_DIAGONAL)
    }

    /// The hash grid's finest resolution for `cams`: `FINEST_CELLS_PER_PIXEL` cells a pixel
    /// across the cube at its centre (a multiple of 16 in [64, 2048]). instant-ngp's 2048
    /// is about that for its 800-pixel synthetic scenes; finer levels than the images resolve
    /// only add hash collisions and noise to fit.
    pub fn footprint_resolution(&self, cams: &[Camera]) -> u32 {
        let Some(pixels) = self.pixels_across(cams) else {
            return MAX_FINEST_RESOLUTION;
        };
        let cells = (FINEST_CELLS_PER_PIXEL * pixels).ceil().min(MAX_FINEST_RESOLUTION as f64) as u32;
        cells.next_multiple_of(16).clamp(64, MAX_FINEST_RESOLUTION)
    }
}

/// Cells of the finest hash-grid level a training pixel spans (see
/// [`SceneCube::footprint_resolution`]). Lego at 100×100 (83 pixels across its cube), 120 s
/// on lavapipe, one run each: finest 256 → 25.0 dB, 512 → 24.9, 1024 → 23.1, 2048 → 23.9.
pub const FINEST_CELLS_PER_PIXEL: f64 = 3.0;

/// The finest resolution `footprint_resolution` gives at most (instant-ngp's).
pub const MAX_FINEST_RESOLUTION: u32 = 2048;

/// The cells some camera sees, as a bitfield (cell c: word c/32, bit c%32): a cell is seen
/// if its centre lies in front of a camera and projects inside its image. With `contract`,
/// the grid's cells are of contracted space ([`uncontract`] puts their centres in the world).
pub fn visible_cells(cameras: &[Camera], cube: &SceneCube, res: u32, contract: bool) -> Vec<u32> {
    let n = (res as usize).pow(3);
    let mut words = vec![0u32; n.div_ceil(32)];
    let w2c: Vec<_> = cameras.iter().map(|c| c.c2w.inverse()).collect();
    let lo = DVec3::from(cube.lo.map(f64::from));
    for c in 0..n {
        let (x, y, z) = (c % res as usize, (c / res as usize) % res as usize, c / (res as usize).pow(2));
        let u = (DVec3::new(x as f64, y as f64, z as f64) + 0.5) / res as f64;
        let unit = if contract { uncontract(u) } else { u };
        let p = lo + unit * cube.size as f64;
        let seen = cameras.iter().zip(&w2c).any(|(cam, m)| {
            let q = m.transform_point3(p);
            if q.z <= 0.0 {
                return false;
            }
            let (px, py) = (cam.fx * q.x / q.z + cam.cx, cam.fy * q.y / q.z + cam.cy);
            (0.0..cam.width as f64).contains(&px) && (0.0..cam.height as f64).contains(&py)
        });
        if seen {
            words[c / 32] |= 1 << (c % 32);
        }
    }
    words
}

/// `shaders/march.wgsl`'s `contract_unit`, in its f32 arithmetic: a point in the cube's unit
/// coordinates to the grid's contracted ones (the cube in the middle half, all of space beyond
/// it in the shell around), and its max norm after `x = 2 p - 1`.
pub fn contract_unit(p: [f32; 3]) -> ([f32; 3], f32) {
    let x: [f32; 3] = std::array::from_fn(|a| 2.0 * p[a] - 1.0);
    let n = x[0].abs().max(x[1].abs()).max(x[2].abs());
    let c = if n > 1.0 {
        let r = 1.0 / n;
        let f = (2.0 - r) * r;
        std::array::from_fn(|a| x[a] * f)
    } else {
        x
    };
    (std::array::from_fn(|a| (c[a] + 2.0) * 0.25), n)
}

/// The point of the cube's unit coordinates that the contraction (`shaders/march.wgsl`'s
/// `contract_unit`) maps to `u` (inside the grid's outer edge).
pub fn uncontract(u: DVec3) -> DVec3 {
    let c = 4.0 * u - 2.0;
    let n = c.abs().max_element();
    let x = if n <= 1.0 { c } else { c * (1.0 / (2.0 - n) / n) };
    (x + 1.0) * 0.5
}

/// The marching uniform of a grid of `res`³ cells over `cube` with step `dt`; with `contract`,
/// over all of space contracted into the grid (see `shaders/march.wgsl`).
pub fn march_params(cube: &SceneCube, res: u32, dt: f32, contract: bool, s: &MarchSettings) -> MarchGpu {
    let ds = dt as f64 / cube.size as f64;
    // Lattice positions along the diagonal, with slack for the jitter; a contracted march
    // crosses the cube and, on either side of it, about as many steps again.
    let diagonal_steps = (3f64.sqrt() / ds).ceil() as u32 + 2;
    let (max_steps, crop_lo, crop_hi) = if contract {
        (4 * diagonal_steps, [f32::MIN; 3], [f32::MAX; 3])
    } else {
        (diagonal_steps, [0.0; 3], [1.0; 3])
    };
    MarchGpu {
        lo: cube.lo,
        size: cube.size,
        inv_size: (1.0 / cube.size as f64) as f32,
        ds: ds as f32,
        inv_ds: (1.0 / ds) as f32,
        dt,
        res,
        max_samples: s.max_samples_per_ray,
        max_steps,
        capacity: s.capacity,
        jitter: s.training as u32,
        seed: s.seed,
        step: s.step,
        contract: contract as u32,
        crop_lo,
        round_samples: 0,
        crop_hi,
        fresh: 0,
    }
}

/// Marching settings of one `record_march`.
#[derive(Clone, Copy, Debug)]
pub struct MarchSettings {
    /// Jitter each ray's start (training) or not (rendering).
    pub training: bool,
    pub seed: u32,
    pub step: u32,
    /// Packed samples the `samples` buffer holds.
    pub capacity: u32,
    pub max_samples_per_ray: u32,
}

/// The caller's buffers of a march (see `kernels::march::MarchBuffers`; the grid adds its
/// bitfield).
pub struct MarchIo<'a> {
    /// `MarchGpu` uniform (`OccupancyGrid::march_params_buffer`).
    pub params: &'a wgpu::Buffer,
    /// `Batch`: reads `n_rays`, writes `n_samples`.
    pub batch: &'a wgpu::Buffer,
    pub rays: &'a wgpu::Buffer,
    /// `(first, count)` per ray.
    pub ray_ranges: &'a wgpu::Buffer,
    /// `kernels::march::block_sums_len(max rays)` u32.
    pub block_sums: &'a wgpu::Buffer,
    /// Two vec4 per packed sample.
    pub samples: &'a wgpu::Buffer,
    /// Where each ray paused, for marches in rounds (`MarchGpu::round_samples`); None: a
    /// march in one go.
    pub resume: Option<&'a wgpu::Buffer>,
}

/// The occupancy grid: density, bitfield and mask over res³ cells of the scene cube, the
/// update's points and the marching kernel.
pub struct OccupancyGrid {
    pub cube: SceneCube,
    pub res: u32,
    /// The grid covers all of space contracted (unbounded scenes), not just the cube.
    pub contract: bool,
    /// March step in world units.
    pub dt: f32,
    kernel: Occupancy,
    march: March,
    /// The march's `resume` binding, which marches in one go never touch.
    no_rounds: wgpu::Buffer,
    params: wgpu::Buffer,
    /// f32 per cell: optical thickness over `THICKNESS_STEPS` a diagonal, sigma times
    /// [`OccupancyGrid::thickness_dt`].
    pub density: wgpu::Buffer,
    /// Occupied cells (cell c: word c/32, bit c%32).
    pub bits: wgpu::Buffer,
    pub mask: wgpu::Buffer,
    tmp: wgpu::Buffer,
    /// vec4 per point of an update (room for every cell).
    pub points: wgpu::Buffer,
    /// f32: `[0]` the mean density at the last update, `[1]` the occupancy threshold.
    pub stats: wgpu::Buffer,
}

impl OccupancyGrid {
    /// A grid with exp activation; `dt` is the march step (`SceneCube::dt`).
    pub fn new(ctx: &GpuContext, cube: SceneCube, res: u32, mask: &[u32], dt: f32) -> Result<Self> {
        Self::with_activation(ctx, cube, res, mask, dt, Activation::Exp)
    }

    pub fn with_activation(
        ctx: &GpuContext,
        cube: SceneCube,
        res: u32,
        mask: &[u32],
        dt: f32,
        activation: Activation,
    ) -> Result<Self> {
        if !res.is_power_of_two() || !OCCUPANCY_RES.contains(&res) {
            return Err(Error::Config(format!(
                "occupancy grid resolution {res}: a power of two in {OCCUPANCY_RES:?}"
            )));
        }
        let n = res.pow(3);
        if mask.len() != (n / 32) as usize {
            return Err(Error::Config(format!("visibility mask of {} words for {n} cells", mask.len())));
        }
        if !(dt > 0.0 && cube.size > 0.0) {
            return Err(Error::Config(format!(
                "march step {dt} and cube side {} must be positive",
                cube.size
            )));
        }
        Ok(OccupancyGrid {
            cube,
            contract: false,
            res,
            dt,
            kernel: Occupancy::new(ctx, activation)?,
            march: March::new(ctx)?,
            no_rounds: ctx.storage("march resume (unused)", 16),
            params: ctx.uniform_init("occupancy params", &OccupancyGpu::default()),
            density: ctx.storage_init("occupancy density", &vec![0f32; n as usize]),
            // Before the first update every visible cell counts as occupied.
            bits: ctx.storage_init("occupancy bits", mask),
            mask: ctx.storage_init("occupancy mask", mask),
            tmp: ctx.storage_init("occupancy tmp", &vec![0u32; n as usize]),
            points: ctx.storage("occupancy points", n as u64 * 16),
            stats: ctx.storage_init("occupancy stats", &vec![0f32; 2 + (n / GROUP) as usize]),
        })
    }

    pub fn n_cells(&self) -> u32 {
        self.res.pow(3)
    }

    /// The length, world units, over which the grid takes a cell's optical thickness.
    pub fn thickness_dt(&self) -> f32 {
        self.cube.dt(THICKNESS_STEPS)
    }

    /// Whether step `step` updates the grid (before it marches).
    pub fn needs_update(&self, step: u32) -> bool {
        step.is_multiple_of(UPDATE_EVERY)
    }

    /// Points an update at `step` evaluates: every cell during warm-up, else half of them.
    pub fn n_points(&self, step: u32) -> u32 {
        if step < WARMUP_STEPS {
            self.n_cells()
        } else {
            self.n_cells() / 2
        }
    }

    /// The update's uniform for `step`.
    pub fn update_params(&self, step: u32, seed: u32) -> OccupancyGpu {
        let n = self.n_cells();
        OccupancyGpu {
            res: self.res,
            n_cells: n,
            n_points: self.n_points(step),
            n_uniform: n / 4,
            seed,
            step,
            all_cells: (step < WARMUP_STEPS) as u32,
            dt: self.thickness_dt(),
        }
    }

    /// The bind group of updates reading the density pre-activation of point p at
    /// `field[p * stride + col]` (f32), sizes in `batch`.
    pub fn bind_update(
        &self,
        ctx: &GpuContext,
        batch: &wgpu::Buffer,
        field: &wgpu::Buffer,
        col: u32,
        stride: u32,
    ) -> wgpu::BindGroup {
        self.bind_splat(ctx, batch, field, col, stride, 0)
    }

    /// The bind group of the splat of a chunk of points: point `first + p` has its density
    /// pre-activation at `field[p * stride + col]`, `batch.n_points` the chunk's count.
    pub fn bind_splat(
        &self,
        ctx: &GpuContext,
        batch: &wgpu::Buffer,
        field: &wgpu::Buffer,
        col: u32,
        stride: u32,
        first: u32,
    ) -> wgpu::BindGroup {
        let layout =
            ctx.uniform_init("occupancy field layout", &FieldLayoutGpu { col, stride, first, _pad: 0 });
        self.kernel.bind(
            ctx,
            &OccupancyBuffers {
                params: &self.params,
                layout: &layout,
                batch,
                points: &self.points,
                field,
                tmp: &self.tmp,
                density: &self.density,
                mask: &self.mask,
                bits: &self.bits,
                stats: &self.stats,
            },
        )
    }

    /// Writes the points of the update at `step` into `points` and `batch.n_points` (the
    /// integrator then evaluates the density pre-activation there). Sets the update's
    /// uniform: one update per submission.
    pub fn record_points(
        &self,
        ctx: &GpuContext,
        pass: &mut wgpu::ComputePass<'_>,
        bind: &wgpu::BindGroup,
        step: u32,
        seed: u32,
    ) {
        let prm = self.update_params(step, seed);
        ctx.queue.write_buffer(&self.params, 0, bytemuck::bytes_of(&prm));
        self.kernel.points(pass, bind, prm.n_points);
    }

    /// The splat of a chunk of `n` evaluated points (a bind from `bind_splat`).
    pub fn record_splat(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n: u32) {
        self.kernel.splat(pass, bind, n);
    }

    /// After the splats: decay, mask, mean and bitfield over every cell.
    pub fn record_cells_update(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup) {
        self.kernel.update(pass, bind, self.n_cells());
    }

    /// The grid's density and bits (for a checkpoint; the learner adds its measurement).
    pub fn state(&self, ctx: &GpuContext) -> Result<crate::state::OccupancyState> {
        Ok(crate::state::OccupancyState {
            density: ctx.read_all(&self.density)?,
            bits: ctx.read_all(&self.bits)?,
            measured: None,
        })
    }

    /// Takes over a checkpoint's density and bits.
    pub fn restore(&self, ctx: &GpuContext, state: &crate::state::OccupancyState) -> Result<()> {
        let n = self.n_cells() as usize;
        if state.density.len() != n || state.bits.len() != n.div_ceil(32) {
            return Err(Error::Config(format!(
                "an occupancy state of {} cells for a grid of {n}",
                state.density.len()
            )));
        }
        ctx.queue.write_buffer(&self.density, 0, bytemuck::cast_slice(&state.density));
        ctx.queue.write_buffer(&self.bits, 0, bytemuck::cast_slice(&state.bits));
        Ok(())
    }

    /// The update at `step` from the evaluated points: max, decay, mask, mean, bitfield.
    pub fn record_update(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, step: u32) {
        self.kernel.splat(pass, bind, self.n_points(step));
        self.kernel.update(pass, bind, self.n_cells());
    }

    /// The mean density at the last update (a readback: for logs, not every step).
    pub fn read_mean(&self, ctx: &GpuContext) -> Result<f32> {
        Ok(ctx.read::<f32>(&self.stats, 0, 1)?[0])
    }

    /// The marching uniform for `settings`.
    pub fn march_params(&self, s: &MarchSettings) -> MarchGpu {
        march_params(&self.cube, self.res, self.dt, self.contract, s)
    }

    /// A marching uniform, written with `write_march_params` (one per march in a submission).
    pub fn march_params_buffer(&self, ctx: &GpuContext) -> wgpu::Buffer {
        ctx.uniform_init("march params", &MarchGpu::default())
    }

    pub fn write_march_params(&self, ctx: &GpuContext, buffer: &wgpu::Buffer, s: &MarchSettings) {
        ctx.queue.write_buffer(buffer, 0, bytemuck::bytes_of(&self.march_params(s)));
    }

    /// The bind group of marches (`io.params` from `march_params_buffer`).
    pub fn bind_march(&self, ctx: &GpuContext, io: &MarchIo<'_>) -> wgpu::BindGroup {
        self.march.bind(
            ctx,
            &MarchBuffers {
                params: io.params,
                batch: io.batch,
                rays: io.rays,
                bits: &self.bits,
                ray_ranges: io.ray_ranges,
                block_sums: io.block_sums,
                samples: io.samples,
                resume: io.resume.unwrap_or(&self.no_rounds),
            },
        )
    }

    /// The march's scan alone over counts another pass wrote into a bind's `ray_ranges`.
    pub fn record_scan(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n_rays: u32) {
        self.march.record_scan(pass, bind, n_rays);
    }

    /// Marches the batch's rays: `ray_ranges`, `batch.n_samples` and the packed samples.
    /// With `args`, dispatches indirectly over `batch.n_rays`; else over `n_rays`.
    pub fn record_march(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bind: &wgpu::BindGroup,
        n_rays: u32,
        args: Option<&DispatchArgs>,
    ) {
        match args {
            Some(args) => self.march.record_indirect(pass, bind, args),
            None => self.march.record(pass, bind, n_rays),
        }
    }
}
