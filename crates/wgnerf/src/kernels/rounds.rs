//! Host side of `shaders/rounds.wgsl`: the size of each round of a render in rounds, worked
//! out on the GPU from the rays the last round left going.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::kernels::whole;

/// Mirrors `struct Rounds` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct RoundsGpu {
    pub tile_rays: u32,
    /// Packed samples a tile has room for.
    pub capacity: u32,
    /// Samples a ray marches at most.
    pub max_samples: u32,
    /// Samples a tile ray in the first round.
    pub first: u32,
}

/// Mirrors `struct RoundState` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct RoundStateGpu {
    /// Rays still going (added to by `volume.wgsl`'s `render_round`, which binds the buffer as
    /// its counter: so first).
    pub alive: u32,
    /// Rounds sized so far in the tile.
    pub round: u32,
    /// The next round's samples a ray, for the march's uniform.
    pub round_samples: u32,
    pub _pad: u32,
}

/// Rounds after which `first` stops doubling (the shader's).
pub const MAX_DOUBLINGS: u32 = 16;

/// Byte offset of `round_samples` in the state buffer.
pub const ROUND_SAMPLES_AT: u64 = std::mem::offset_of!(RoundStateGpu, round_samples) as u64;

pub struct Rounds {
    kernel: Kernel,
    params: wgpu::Buffer,
    settings: RoundsGpu,
    /// The tile's `RoundStateGpu`.
    pub state: wgpu::Buffer,
}

impl Rounds {
    pub fn new(ctx: &GpuContext, settings: RoundsGpu) -> Result<Self> {
        use Binding::*;
        let kernel = Kernel::new(
            ctx,
            "rounds",
            &crate::shaders::source("rounds"),
            &["start", "size"],
            &[Uniform, StorageRead, Storage],
            &[],
        )?;
        Ok(Rounds {
            kernel,
            params: ctx.uniform_init("rounds", &settings),
            settings,
            state: ctx.storage_init("round state", &[RoundStateGpu::default()]),
        })
    }

    /// The bind group over the batch whose rays are rendered (`n_rays` is read).
    pub fn bind(&self, ctx: &GpuContext, batch: &wgpu::Buffer) -> wgpu::BindGroup {
        self.kernel.bind(ctx, &[whole(&self.params), whole(batch), whole(&self.state)])
    }

    /// A tile's rays all going, no round sized yet.
    pub fn record_start(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup) {
        self.kernel.dispatch(pass, 0, bind, 1);
    }

    /// The next round's samples a ray; the rays going counted anew from 0.
    pub fn record_size(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup) {
        self.kernel.dispatch(pass, 1, bind, 1);
    }

    /// Rounds that take every ray of a tile to its end, whatever the scene: each round gives
    /// a ray going at least `first` doubled each round, or the room shared among all the tile's
    /// rays, or `max_samples`, whichever is least.
    pub fn to_finish(&self) -> u32 {
        let s = self.settings;
        let floor = (s.capacity / s.tile_rays.max(1)).max(1).min(s.max_samples);
        let (mut marched, mut rounds) = (0u64, 0u32);
        while marched < s.max_samples as u64 {
            let doubled = (s.first as u64) << rounds.min(MAX_DOUBLINGS);
            marched += doubled.min(floor as u64).min(s.max_samples as u64).max(1);
            rounds += 1;
        }
        rounds
    }
}
