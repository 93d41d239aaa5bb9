//! Host side of `shaders/march.wgsl`: ray marching through the occupancy grid into packed
//! samples, with the prefix sum over rays on the GPU.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::kernels::dispatch_args::{Count, DispatchArgs};
use crate::kernels::whole;

/// Rays per workgroup of the per-ray passes (and per block of the scan).
pub const GROUP: u32 = 64;
/// `ray_ranges` entry of a dropped ray: `(DROPPED, 0)`. Only the shaders act on one (renders
/// drop no ray); the reference and the tests read it.
#[cfg(feature = "internals")]
pub const DROPPED: u32 = u32::MAX;
/// A ray's `resume` state in rounds (`batch.wgsl`'s `RESUME_*`): 0 (a cleared buffer) not
/// yet marched, paused after a round, done. The renderer only clears them; the reference and
/// the tests read them.
#[cfg(feature = "internals")]
pub const RESUME_PAUSED: u32 = 1;
#[cfg(feature = "internals")]
pub const RESUME_DONE: u32 = 2;

/// Mirrors `struct March` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct MarchGpu {
    pub lo: [f32; 3],
    pub size: f32,
    pub inv_size: f32,
    pub ds: f32,
    pub inv_ds: f32,
    pub dt: f32,
    pub res: u32,
    pub max_samples: u32,
    pub max_steps: u32,
    pub capacity: u32,
    pub jitter: u32,
    pub seed: u32,
    pub step: u32,
    /// 1: the space beyond the cube contracted into the grid (unbounded scenes).
    pub contract: u32,
    /// The part of the cube marched, in its unit coordinates: `[0; 3]` to `[1; 3]`, or a crop
    /// box's ([`MarchGpu::cropped`]).
    pub crop_lo: [f32; 3],
    /// Samples a ray emits per march at most, pausing there (renders in rounds); 0: the
    /// whole march at once.
    pub round_samples: u32,
    pub crop_hi: [f32; 3],
    /// 1: every ray starts afresh in this round, whatever `resume` holds from an earlier
    /// march (a training step's first round, where `resume` is the last step's).
    pub fresh: u32,
}

impl MarchGpu {
    /// Marches only inside `lo..hi` (unit coordinates of the cube; a bounded march keeps to
    /// the cube as well): what lies outside is never sampled, so it shows the background.
    pub fn cropped(self, lo: [f32; 3], hi: [f32; 3]) -> Self {
        if self.contract != 0 {
            return MarchGpu { crop_lo: lo, crop_hi: hi, ..self };
        }
        MarchGpu { crop_lo: lo.map(|v| v.clamp(0.0, 1.0)), crop_hi: hi.map(|v| v.clamp(0.0, 1.0)), ..self }
    }
}

/// The buffers of one march (caller-owned).
pub struct MarchBuffers<'a> {
    /// `MarchGpu` uniform.
    pub params: &'a wgpu::Buffer,
    /// `Batch`: reads `n_rays`, writes `n_samples`.
    pub batch: &'a wgpu::Buffer,
    /// Two vec4 per ray (`camera_rays.wgsl`'s layout).
    pub rays: &'a wgpu::Buffer,
    /// The occupancy bitfield.
    pub bits: &'a wgpu::Buffer,
    /// `(first, count)` per ray.
    pub ray_ranges: &'a wgpu::Buffer,
    /// u32 per GROUP rays (`block_sums_len`).
    pub block_sums: &'a wgpu::Buffer,
    /// Two vec4 per packed sample, `capacity` samples.
    pub samples: &'a wgpu::Buffer,
    /// `(k, s bits, samples before, state)` per ray, where rounds pause (read and written
    /// only when `round_samples` > 0: at least 16 bytes otherwise).
    pub resume: &'a wgpu::Buffer,
}

pub struct March {
    kernel: Kernel,
}

/// Workgroups of the single-workgroup pass between the per-ray ones.
const TOTALS: u32 = 1;

impl March {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Binding::*;
        let kernel = Kernel::new(
            ctx,
            "march",
            &crate::shaders::source("march"),
            &["count", "scan_blocks", "scan_totals", "apply", "write"],
            &[Uniform, Storage, StorageRead, StorageRead, Storage, Storage, Storage, Storage],
            &constants(),
        )?;
        Ok(March { kernel })
    }

    pub fn bind(&self, ctx: &GpuContext, b: &MarchBuffers<'_>) -> wgpu::BindGroup {
        self.kernel.bind(
            ctx,
            &[
                whole(b.params),
                whole(b.batch),
                whole(b.rays),
                whole(b.bits),
                whole(b.ray_ranges),
                whole(b.block_sums),
                whole(b.samples),
                whole(b.resume),
            ],
        )
    }

    /// All passes over `n_rays` rays (at least `batch.n_rays`).
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n_rays: u32) {
        let groups = n_rays.div_ceil(GROUP);
        for entry in 0..5 {
            self.kernel.dispatch(pass, entry, bind, if entry == 2 { TOTALS } else { groups });
        }
    }

    /// The scan alone (offsets from the counts in `ray_ranges`, `batch.n_samples`, rays past
    /// the capacity dropped) over `n_rays` rays: for counts another pass wrote.
    pub fn record_scan(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, n_rays: u32) {
        let groups = n_rays.div_ceil(GROUP).max(1);
        for entry in 1..4 {
            self.kernel.dispatch(pass, entry, bind, if entry == 2 { TOTALS } else { groups });
        }
    }

    /// All passes over `batch.n_rays` rays, sized by `args` (written from the same batch).
    pub fn record_indirect(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        bind: &wgpu::BindGroup,
        args: &DispatchArgs,
    ) {
        let offset = DispatchArgs::offset(Count::Rays, GROUP);
        for entry in 0..5 {
            if entry == 2 {
                self.kernel.dispatch(pass, entry, bind, TOTALS);
            } else {
                self.kernel.dispatch_indirect(pass, entry, bind, &args.args, offset);
            }
        }
    }
}

/// Length in u32 of `block_sums` for up to `max_rays` rays.
pub fn block_sums_len(max_rays: u32) -> u32 {
    max_rays.div_ceil(GROUP).max(1)
}

/// The override constants of `march.wgsl`.
pub fn constants() -> Vec<(&'static str, f64)> {
    vec![("SALT_MARCH", crate::rng::SALT_MARCH as f64)]
}
