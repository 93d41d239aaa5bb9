//! Host side of `shaders/view_tiles.wgsl`: a view's tiles taken from a cursor on the GPU
//! (`next`) and stored into its image once rendered (`store`), so that a whole view, or a
//! band of its rows, can be recorded into one encoder without reading anything back.

use crate::error::Result;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::kernels::whole;

/// Pixels per `store` workgroup.
const GROUP: u32 = 64;

/// Texel layouts of the image (the shader's `FORMAT_*`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Format {
    /// Bytes r, g, b, a: unorm, clamped to [0, 1] and rounded.
    Rgba8 = 0,
    /// Bytes b, g, r, a.
    Bgra8 = 1,
    /// Four f32 words.
    Rgba32Float = 2,
}

impl Format {
    /// u32 words a texel takes.
    pub fn words(self) -> u32 {
        match self {
            Format::Rgba32Float => 4,
            Format::Rgba8 | Format::Bgra8 => 1,
        }
    }
}

/// What a texel shows (the shader's `SHOW_*`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Show {
    /// RGB over the background, A the opacity.
    #[default]
    Colour,
    /// The depth of what the ray hit, turbo from `near` (blue) to `far` (red), faded by
    /// opacity, black where it hit nothing; A 1.
    Depth {
        /// The depth shown blue.
        near: f32,
        /// The depth shown red.
        far: f32,
    },
    /// The accumulated opacity as grey; A 1.
    Opacity,
}

impl Show {
    /// The shader's `SHOW_*` code and the depth range.
    pub fn code(self) -> (u32, f32, f32) {
        match self {
            Show::Colour => (0, 0.0, 1.0),
            Show::Depth { near, far } => (1, near, far),
            Show::Opacity => (2, 0.0, 1.0),
        }
    }
}

/// Mirrors `struct ViewTiles` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct ViewTilesGpu {
    /// The pixel after the band's last (the cursor starts at its first).
    pub end: u32,
    /// Pixels a tile takes at most.
    pub tile_pixels: u32,
    pub rays_per_pixel: u32,
    /// Fixed samples a ray (bins), or 0 where the estimator counts its own.
    pub samples_per_ray: u32,
    pub width: u32,
    /// u32 words an image row takes.
    pub row_words: u32,
    /// A `Format` discriminant.
    pub format: u32,
    /// The band's first row: the image's row 0.
    pub row0: u32,
    /// A `Show` code.
    pub show: u32,
    /// `Show::Depth`'s range.
    pub near: f32,
    pub far: f32,
    pub _pad: u32,
}

/// Mirrors `struct Cursor` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct CursorGpu {
    /// The first pixel not stored yet.
    pub next: u32,
    /// The current tile's first pixel.
    pub first: u32,
    /// The current tile's pixels.
    pub n_pixels: u32,
    pub _pad: u32,
}

/// The buffers of one view (caller-owned).
pub struct ViewTilesBuffers<'a> {
    /// A `ViewTilesGpu` uniform.
    pub params: &'a wgpu::Buffer,
    /// A `CursorGpu`, `next` the band's first pixel at its start.
    pub cursor: &'a wgpu::Buffer,
    /// The `Batch` the tile's passes run on.
    pub batch: &'a wgpu::Buffer,
    /// `(first, count)` per ray of the tile.
    pub ray_ranges: &'a wgpu::Buffer,
    /// RGBA per pixel of the tile (the volume renderer's).
    pub color: &'a wgpu::Buffer,
    /// `row_words` words a row of the band.
    pub image: &'a wgpu::Buffer,
    /// `sum w t` per pixel of the tile (the volume renderer's depth).
    pub depth: &'a wgpu::Buffer,
}

pub struct ViewTiles {
    kernel: Kernel,
}

impl ViewTiles {
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        use Binding::*;
        let kernel = Kernel::new(
            ctx,
            "view_tiles",
            &crate::shaders::source("view_tiles"),
            &["next", "store"],
            &[Uniform, Storage, Storage, StorageRead, StorageRead, Storage, StorageRead],
            &[],
        )?;
        Ok(ViewTiles { kernel })
    }

    pub fn bind(&self, ctx: &GpuContext, b: &ViewTilesBuffers<'_>) -> wgpu::BindGroup {
        self.kernel.bind(
            ctx,
            &[
                whole(b.params),
                whole(b.cursor),
                whole(b.batch),
                whole(b.ray_ranges),
                whole(b.color),
                whole(b.image),
                whole(b.depth),
            ],
        )
    }

    /// Takes the next tile and sizes the batch for it.
    pub fn record_next(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup) {
        self.kernel.dispatch(pass, 0, bind, 1);
    }

    /// Stores the tile's pixels, of which there are at most `tile_pixels`.
    pub fn record_store(&self, pass: &mut wgpu::ComputePass<'_>, bind: &wgpu::BindGroup, tile_pixels: u32) {
        self.kernel.dispatch(pass, 1, bind, tile_pixels.div_ceil(GROUP));
    }
}
