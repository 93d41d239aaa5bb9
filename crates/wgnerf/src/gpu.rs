//! The GPU context: adapter choice, the limits and features we request, buffer helpers,
//! readback, and the compute-kernel wrapper every pass is built on.
//!
//! An app needs only [`GpuContext`]: opened by wgnerf ([`GpuContext::new`]) or wrapping the
//! app's own device ([`GpuContext::from_device`]). The kernel wrapper, its bindings, uniform
//! slots and the buffer helpers are internal plumbing, `#[doc(hidden)]` rather than gated by
//! the `internals` feature because every kernel module and the models build on them.

use std::sync::{Arc, Mutex};

use wgpu::util::DeviceExt;

use crate::error::{Error, Result};

/// Byte pattern written into buffers that a kernel is expected to overwrite (NaN as f32,
/// `u32::MAX` as u32), so an element no invocation wrote shows up in comparisons.
#[doc(hidden)]
pub const POISON_BYTE: u8 = 0xff;

const NO_ADAPTER_HINT: &str = "no GPU adapter found: wgnerf needs a Vulkan, Metal or DX12 driver; \
on Linux without a GPU install the software rasterizer lavapipe (Debian/Ubuntu: \
`apt-get install mesa-vulkan-drivers`)";

/// What a device was created with, for reports and benchmark output.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct AdapterSummary {
    /// The adapter's name (`llvmpipe (LLVM 15.0.7, 256 bits)`, `NVIDIA GeForce RTX 4090`).
    pub name: String,
    /// `Vulkan`, `Metal`, `Dx12` or `Gl`.
    pub backend: String,
    /// `DiscreteGpu`, `IntegratedGpu`, `VirtualGpu`, `Cpu` or `Other`.
    pub device_type: String,
    /// Driver name and version, as the driver reports them.
    pub driver: String,
}

impl AdapterSummary {
    /// A CPU rasterizer (lavapipe, WARP, SwiftShader): defaults that suit it differ.
    pub fn is_cpu(&self) -> bool {
        self.device_type == "Cpu"
    }

    fn from_info(info: &wgpu::AdapterInfo) -> Self {
        AdapterSummary {
            name: info.name.clone(),
            backend: format!("{:?}", info.backend),
            device_type: format!("{:?}", info.device_type),
            driver: format!("{} {}", info.driver, info.driver_info).trim().to_string(),
        }
    }
}

impl std::fmt::Display for AdapterSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({}, {}, {})", self.name, self.backend, self.device_type, self.driver)
    }
}

/// A graphics API wgpu drives, to open an adapter through.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    /// Vulkan (Linux, Windows, Android; lavapipe without a GPU).
    Vulkan,
    /// OpenGL ES 3.1 / OpenGL through EGL: a way out where the Vulkan driver misbehaves.
    Gl,
    /// Metal (macOS, iOS).
    Metal,
    /// Direct3D 12 (Windows).
    Dx12,
}

impl Backend {
    fn backends(self) -> wgpu::Backends {
        match self {
            Backend::Vulkan => wgpu::Backends::VULKAN,
            Backend::Gl => wgpu::Backends::GL,
            Backend::Metal => wgpu::Backends::METAL,
            Backend::Dx12 => wgpu::Backends::DX12,
        }
    }
}

impl std::str::FromStr for Backend {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "vulkan" => Ok(Backend::Vulkan),
            "gl" => Ok(Backend::Gl),
            "metal" => Ok(Backend::Metal),
            "dx12" => Ok(Backend::Dx12),
            _ => Err(Error::config(format!("unknown backend '{s}' (vulkan, gl, metal or dx12)"))),
        }
    }
}

/// An instance of `backend`, or by default of every native back end but GL (GL is chosen
/// only by name: where Vulkan works it is the faster and better-tested path). An app that
/// draws into a window makes its surface on it, then opens the device with
/// [`GpuContext::open_for_surface`].
pub fn instance(backend: Option<Backend>) -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    desc.backends &= backend
        .map_or(wgpu::Backends::VULKAN | wgpu::Backends::METAL | wgpu::Backends::DX12, Backend::backends);
    wgpu::Instance::new(desc)
}

/// Every adapter wgpu sees (of `backend`, else of the default back ends), in the order
/// `GpuContext::new` prefers them.
pub fn list_adapters(backend: Option<Backend>) -> Vec<AdapterSummary> {
    sorted_adapters(&instance(backend)).iter().map(|a| AdapterSummary::from_info(&a.get_info())).collect()
}

fn rank(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

fn sorted_adapters(instance: &wgpu::Instance) -> Vec<wgpu::Adapter> {
    let mut adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
    adapters.sort_by_key(|a| rank(a.get_info().device_type));
    adapters
}

/// The first of `adapters` (sorted, not empty) whose name contains `choice`, else the first.
fn pick(adapters: Vec<wgpu::Adapter>, choice: Option<&str>) -> Result<wgpu::Adapter> {
    let Some(name) = choice else {
        return Ok(adapters.into_iter().next().expect("checked non-empty"));
    };
    let needle = name.to_lowercase();
    let names: Vec<String> = adapters.iter().map(|a| a.get_info().name).collect();
    adapters.into_iter().find(|a| a.get_info().name.to_lowercase().contains(&needle)).ok_or_else(|| {
        Error::NoAdapter(format!("no GPU adapter matches '{name}'; available: {}", names.join(", ")))
    })
}

/// A device with the limits wgnerf asks for, plus the error sink that replaces wgpu's
/// panicking default handler.
///
/// Every wgnerf object holds an `Arc<GpuContext>`; several models and trainers may share one.
///
/// ```no_run
/// let ctx = wgnerf::GpuContext::new(None)?;
/// println!("training on {}", ctx.adapter);
/// # Ok::<(), wgnerf::Error>(())
/// ```
pub struct GpuContext {
    /// The device every buffer and pipeline of wgnerf lives on.
    pub device: wgpu::Device,
    /// The queue wgnerf submits to.
    pub queue: wgpu::Queue,
    /// What the device runs on, for reports.
    pub adapter: AdapterSummary,
    /// The device's limits, which wgnerf sizes its chunks and tiles by.
    pub limits: wgpu::Limits,
    /// The device's features (wgnerf uses only `TIMESTAMP_QUERY`, where present, for benchmarks).
    pub features: wgpu::Features,
    /// Errors the device reported, where wgnerf owns its error handler (`None`: the app's
    /// device, whose errors wgnerf catches in error scopes around its calls).
    errors: Option<Arc<Mutex<Vec<String>>>>,
    /// Fill every buffer made by `create_buffer` with `POISON_BYTE` (tests set this).
    #[doc(hidden)]
    pub poison_new_buffers: bool,
    /// Bind every `var<uniform>` of a kernel as a read-only storage buffer instead (set on
    /// lavapipe; see `uniforms_leak`). Set before building kernels.
    #[doc(hidden)]
    pub uniforms_as_storage: bool,
    /// Forces the fused MLPs' kernel style: `Some(true)` the lanes kernels where they fit,
    /// `Some(false)` the tiled ones; `None` picks by adapter (for side-by-side benchmarks).
    /// Set before building kernels.
    #[doc(hidden)]
    pub mlp_lanes: Option<bool>,
}

/// Whether the adapter is Mesa's lavapipe (llvmpipe), whose Vulkan driver "inlines" uniform
/// values that a shader tests in an `if` or loop condition: on every bind of such a pipeline
/// it recompiles the shader with the current values as constants through LLVM and keeps the
/// result. Mesa 22.3 does so with no cache at all (a few hundred kB of host memory per bound
/// dispatch, never given back while the device lives); later versions cache one variant per
/// distinct value, which still grows with every step and tile (chunk offsets, step counters).
/// Storage-buffer loads are never inlined, so on lavapipe uniforms are bound as storage.
#[doc(hidden)]
pub fn uniforms_leak(info: &wgpu::AdapterInfo) -> bool {
    let name = info.name.to_lowercase();
    info.backend == wgpu::Backend::Vulkan && (name.contains("llvmpipe") || name.contains("lavapipe"))
}

impl GpuContext {
    /// Opens the adapter named by `choice` (a substring of its name), else the best one: a
    /// real GPU before lavapipe.
    pub fn new(choice: Option<&str>) -> Result<Self> {
        Self::open(choice, None)
    }

    /// As [`Self::new`], through `backend` only (`None`: Vulkan, Metal or DX12).
    pub fn open(choice: Option<&str>, backend: Option<Backend>) -> Result<Self> {
        let adapters = sorted_adapters(&instance(backend));
        if adapters.is_empty() {
            let hint = match backend {
                Some(Backend::Gl) => {
                    "no GL adapter found: the GL back end needs EGL and a GL driver (Debian/Ubuntu: \
                                      `apt-get install libegl1 libegl-mesa0`)"
                }
                _ => NO_ADAPTER_HINT,
            };
            return Err(Error::NoAdapter(hint.to_string()));
        }
        Self::from_adapter(pick(adapters, choice)?)
    }

    /// As [`Self::open`], among the adapters of `instance` ([`instance`]) that can present to
    /// `surface`, a window's, with what the surface supports on the adapter chosen: a viewer
    /// trains and draws on one device.
    pub fn open_for_surface(
        instance: &wgpu::Instance,
        surface: &wgpu::Surface<'_>,
        choice: Option<&str>,
    ) -> Result<(Self, wgpu::SurfaceCapabilities)> {
        let adapters: Vec<wgpu::Adapter> =
            sorted_adapters(instance).into_iter().filter(|a| a.is_surface_supported(surface)).collect();
        if adapters.is_empty() {
            return Err(Error::NoAdapter(
                "no GPU adapter can draw into this window (on Linux without a GPU, lavapipe can: \
                 `apt-get install mesa-vulkan-drivers`)"
                    .into(),
            ));
        }
        let adapter = pick(adapters, choice)?;
        let caps = surface.get_capabilities(&adapter);
        Ok((Self::from_adapter(adapter)?, caps))
    }

    fn from_adapter(adapter: wgpu::Adapter) -> Result<Self> {
        let info = adapter.get_info();
        let summary = AdapterSummary::from_info(&info);
        let have = adapter.limits();
        // Ask for the adapter's own maxima of every limit our passes depend on; wgpu's
        // defaults (128 MiB buffers, 16 KiB workgroup memory, 256 invocations) are smaller.
        let limits = wgpu::Limits {
            max_storage_buffer_binding_size: have.max_storage_buffer_binding_size,
            max_buffer_size: have.max_buffer_size,
            max_compute_workgroup_storage_size: have.max_compute_workgroup_storage_size,
            max_compute_invocations_per_workgroup: have.max_compute_invocations_per_workgroup,
            max_compute_workgroup_size_x: have.max_compute_workgroup_size_x,
            max_compute_workgroups_per_dimension: have.max_compute_workgroups_per_dimension,
            max_storage_buffers_per_shader_stage: have.max_storage_buffers_per_shader_stage,
            max_uniform_buffer_binding_size: have.max_uniform_buffer_binding_size,
            max_texture_array_layers: have.max_texture_array_layers,
            max_texture_dimension_2d: have.max_texture_dimension_2d,
            ..wgpu::Limits::downlevel_defaults()
        };
        let needed = Requirements::minimum();
        needed.check(&summary, &limits)?;
        // Timestamps are optional: benchmarks fall back to submit-and-wait without them.
        let features = adapter.features() & wgpu::Features::TIMESTAMP_QUERY;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("wgnerf"),
            required_features: features,
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| Error::Gpu(format!("could not open a device on {summary}: {e}")))?;
        // wgnerf's own device: its handler collects the errors that `check` reports.
        let errors = Arc::new(Mutex::new(Vec::new()));
        let sink = errors.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            sink.lock().unwrap_or_else(|p| p.into_inner()).push(e.to_string());
        }));
        Self::wrap(device, queue, &info, Some(errors))
    }

    /// Wraps an app's own device, so that wgnerf renders into the app's textures and shares its
    /// queue. `info` is the adapter's (`adapter.get_info()`), for reports and driver quirks.
    ///
    /// The device must run compute shaders (Vulkan, Metal or DX12, not GL) and have been
    /// requested with limits of at least [`Requirements::minimum`]'s sizes: 16 MiB storage
    /// bindings, 8 KiB of workgroup memory, 64 invocations a workgroup and 8 storage buffers a
    /// stage; a device short of them is refused with [`Error::Unsupported`] naming the limit.
    /// wgpu's default limits cover them except on downlevel devices, but training, larger
    /// models, and the ngp model's rendering on lavapipe (where wgnerf binds uniforms as
    /// storage buffers) need more: they fail when built, naming the limit. Request the
    /// adapter's own limits (`adapter.limits()`), which also lets wgnerf use bigger chunks.
    ///
    /// The app's uncaptured-error handler is left alone: wgnerf's calls catch the errors of
    /// their own work in error scopes and return them as [`Error::Gpu`].
    ///
    /// ```no_run
    /// # fn app(device: &wgpu::Device, queue: &wgpu::Queue, adapter: &wgpu::Adapter) -> wgnerf::Result<()> {
    /// let ctx = std::sync::Arc::new(wgnerf::GpuContext::from_device(device, queue, &adapter.get_info())?);
    /// # Ok(())
    /// # }
    /// ```
    pub fn from_device(device: &wgpu::Device, queue: &wgpu::Queue, info: &wgpu::AdapterInfo) -> Result<Self> {
        let summary = AdapterSummary::from_info(info);
        if !matches!(info.backend, wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12) {
            return Err(Error::Unsupported {
                adapter: summary.name,
                reason: format!(
                    "the {:?} backend's compute support is too thin for wgnerf (use Vulkan, Metal or DX12)",
                    info.backend
                ),
            });
        }
        Requirements::minimum().check(&summary, &device.limits())?;
        Self::wrap(device.clone(), queue.clone(), info, None)
    }

    fn wrap(
        device: wgpu::Device,
        queue: wgpu::Queue,
        info: &wgpu::AdapterInfo,
        errors: Option<Arc<Mutex<Vec<String>>>>,
    ) -> Result<Self> {
        Ok(GpuContext {
            adapter: AdapterSummary::from_info(info),
            limits: device.limits(),
            features: device.features(),
            device,
            queue,
            errors,
            poison_new_buffers: false,
            uniforms_as_storage: uniforms_leak(info),
            mlp_lanes: None,
        })
    }

    /// Whether the device can time passes (benchmarks fall back to submit-and-wait without).
    pub fn has_timestamps(&self) -> bool {
        self.features.contains(wgpu::Features::TIMESTAMP_QUERY)
    }

    /// The first error wgpu reported since the last call, as an `Error` (on the app's device
    /// they surface at the end of the call, from [`Self::scoped`]).
    pub fn check(&self) -> Result<()> {
        let Some(errors) = &self.errors else { return Ok(()) };
        let mut errors = errors.lock().unwrap_or_else(|p| p.into_inner());
        let first = errors.drain(..).next();
        match first {
            Some(e) => Err(Error::Gpu(e)),
            None => Ok(()),
        }
    }

    /// Runs `f`, one call of wgnerf's API; on the app's device inside error scopes, so that
    /// the errors of its work come back as its `Err` and not to the app's handler.
    pub fn scoped<T>(&self, f: impl FnOnce() -> Result<T>) -> Result<T> {
        if self.errors.is_some() {
            return f();
        }
        use wgpu::ErrorFilter::*;
        let scopes = [OutOfMemory, Validation, Internal].map(|filter| self.device.push_error_scope(filter));
        let out = f();
        // Scopes pop in the reverse order of their pushes.
        let mut first = None;
        for scope in scopes.into_iter().rev() {
            if let Some(e) = pollster::block_on(scope.pop()) {
                first.get_or_insert(e);
            }
        }
        match (out, first) {
            (Ok(_), Some(e)) => Err(Error::Gpu(e.to_string())),
            (out, _) => out,
        }
    }

    /// Blocks until the queue is idle, then reports any GPU error.
    pub fn wait(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Gpu(format!("waiting for the GPU failed: {e}")))?;
        self.check()
    }

    #[doc(hidden)]
    pub fn create_buffer(&self, label: &str, size: u64, usage: wgpu::BufferUsages) -> wgpu::Buffer {
        let size = size.max(4).next_multiple_of(4);
        if self.poison_new_buffers {
            let poison = vec![POISON_BYTE; size as usize];
            return self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: &poison,
                usage,
            });
        }
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size,
            usage,
            mapped_at_creation: false,
        })
    }

    /// A storage buffer the kernels read and write, copyable both ways.
    #[doc(hidden)]
    pub fn storage(&self, label: &str, size: u64) -> wgpu::Buffer {
        self.create_buffer(label, size, storage_usage())
    }

    #[doc(hidden)]
    pub fn storage_init<T: bytemuck::Pod>(&self, label: &str, data: &[T]) -> wgpu::Buffer {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        if bytes.is_empty() {
            return self.storage(label, 4);
        }
        self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: bytes,
            usage: storage_usage(),
        })
    }

    #[doc(hidden)]
    pub fn uniform_init<T: bytemuck::Pod>(&self, label: &str, data: &T) -> wgpu::Buffer {
        self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: bytemuck::bytes_of(data),
            usage: uniform_usage(),
        })
    }

    /// Fills `buffer` with the poison pattern.
    #[doc(hidden)]
    pub fn poison(&self, buffer: &wgpu::Buffer) {
        let poison = vec![POISON_BYTE; buffer.size() as usize];
        self.queue.write_buffer(buffer, 0, &poison);
    }

    /// Copies `len` elements of `T` starting at element `offset` back to the CPU.
    #[doc(hidden)]
    pub fn read<T: bytemuck::Pod>(&self, buffer: &wgpu::Buffer, offset: u64, len: usize) -> Result<Vec<T>> {
        let elem = std::mem::size_of::<T>() as u64;
        let bytes = len as u64 * elem;
        if bytes == 0 {
            return Ok(Vec::new());
        }
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: bytes.next_multiple_of(4),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut encoder = self.device.create_command_encoder(&Default::default());
        encoder.copy_buffer_to_buffer(buffer, offset * elem, &staging, 0, bytes.next_multiple_of(4));
        self.queue.submit([encoder.finish()]);
        let slice = staging.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.wait()?;
        rx.recv()
            .map_err(|_| Error::Gpu("readback never completed".into()))?
            .map_err(|e| Error::Gpu(format!("readback failed: {e}")))?;
        let data =
            slice.get_mapped_range().map_err(|e| Error::Gpu(format!("readback mapping failed: {e}")))?;
        let out = bytemuck::cast_slice::<u8, T>(&data[..bytes as usize]).to_vec();
        drop(data);
        staging.unmap();
        Ok(out)
    }

    /// The texels of mip level 0 of a 2D `texture` with `COPY_SRC` usage and `bytes_per_texel`
    /// bytes a texel, row after row without padding (waits for the GPU).
    pub fn read_texture(&self, texture: &wgpu::Texture, bytes_per_texel: u32) -> Result<Vec<u8>> {
        let (w, h) = (texture.width(), texture.height());
        let row = (w * bytes_per_texel).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT);
        let buffer = self.storage("texture readback", (row * h) as u64);
        let mut encoder = self.device.create_command_encoder(&Default::default());
        encoder.copy_texture_to_buffer(
            texture.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &buffer,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(row),
                    rows_per_image: Some(h),
                },
            },
            wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
        );
        self.queue.submit([encoder.finish()]);
        let padded: Vec<u8> = self.read_all(&buffer)?;
        let used = (w * bytes_per_texel) as usize;
        Ok(padded.chunks(row as usize).flat_map(|r| &r[..used]).copied().collect())
    }

    #[doc(hidden)]
    pub fn read_all<T: bytemuck::Pod>(&self, buffer: &wgpu::Buffer) -> Result<Vec<T>> {
        self.read(buffer, 0, (buffer.size() / std::mem::size_of::<T>() as u64) as usize)
    }
}

/// Usage of uniform buffers: also STORAGE, so they can be bound as storage where
/// `GpuContext::uniforms_as_storage` says so.
#[doc(hidden)]
pub fn uniform_usage() -> wgpu::BufferUsages {
    wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST
}

#[doc(hidden)]
pub fn storage_usage() -> wgpu::BufferUsages {
    wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC
}

/// Limits below which no configuration runs; configurations check their own larger needs
/// with `Requirements::check` before building pipelines.
#[derive(Clone, Debug)]
pub struct Requirements {
    /// Bytes of the largest storage binding (`max_storage_buffer_binding_size`).
    pub storage_binding: u64,
    /// Bytes of workgroup memory (`max_compute_workgroup_storage_size`).
    pub workgroup_storage: u32,
    /// Invocations of the largest workgroup (`max_compute_invocations_per_workgroup`).
    pub invocations: u32,
    /// Storage buffers bound by one kernel (the most of any kernel, for the minimum).
    pub storage_buffers: u32,
}

impl Requirements {
    /// What every configuration needs.
    pub fn minimum() -> Self {
        // WebGPU's default per-stage limit: no kernel binds more (checked by a test).
        Requirements {
            storage_binding: 16 << 20,
            workgroup_storage: 8 << 10,
            invocations: 64,
            storage_buffers: 8,
        }
    }

    /// `Error::Unsupported` naming the first of `limits` short of these.
    pub fn check(&self, adapter: &AdapterSummary, limits: &wgpu::Limits) -> Result<()> {
        let fail = |reason: String| Err(Error::Unsupported { adapter: adapter.name.clone(), reason });
        if limits.max_storage_buffer_binding_size < self.storage_binding {
            return fail(format!(
                "needs storage bindings of {} bytes, adapter allows {}",
                self.storage_binding, limits.max_storage_buffer_binding_size
            ));
        }
        if limits.max_compute_workgroup_storage_size < self.workgroup_storage {
            return fail(format!(
                "needs {} bytes of workgroup memory, adapter allows {} (try narrower hidden layers)",
                self.workgroup_storage, limits.max_compute_workgroup_storage_size
            ));
        }
        if limits.max_storage_buffers_per_shader_stage < self.storage_buffers {
            return fail(format!(
                "needs {} storage buffers per shader stage, the device allows {} (max_storage_buffers_per_shader_stage; request the adapter's own limits)",
                self.storage_buffers, limits.max_storage_buffers_per_shader_stage
            ));
        }
        if limits.max_compute_invocations_per_workgroup < self.invocations
            || limits.max_compute_workgroup_size_x < self.invocations
        {
            return fail(format!(
                "needs workgroups of {} invocations, adapter allows {} (try narrower hidden layers)",
                self.invocations, limits.max_compute_invocations_per_workgroup
            ));
        }
        Ok(())
    }
}

/// How a kernel binding is declared in its bind group layout.
#[derive(Clone, Copy, Debug)]
#[doc(hidden)]
pub enum Binding {
    Storage,
    StorageRead,
    Uniform,
    /// `texture_2d_array<f32>` read with `textureLoad`.
    TextureArray,
    /// Declared in the shader but used by none of the kernel's entry points: left out of
    /// the layout, so a bind group needs nothing there (no stand-in buffers).
    Unused,
}

/// The entry points of one WGSL file, sharing one explicit bind group layout (group 0), so
/// one bind group serves all of them.
#[doc(hidden)]
pub struct Kernel {
    pub label: String,
    pub layout: wgpu::BindGroupLayout,
    /// The binding index of each resource `bind` takes, in order (the `Unused` ones skipped).
    slots: Vec<u32>,
    /// The entry points built, in `new`'s order, and their pipelines.
    entries: Vec<String>,
    pipelines: Vec<wgpu::ComputePipeline>,
}

impl Kernel {
    /// Builds `entries` of `source`; `bindings[i]` declares `@binding(i)`. Pipeline errors come
    /// back as `Error::Gpu` naming the kernel (a binding marked `Unused` that an entry point
    /// uses among them).
    pub fn new(
        ctx: &GpuContext,
        label: &str,
        source: &str,
        entries: &[&str],
        bindings: &[Binding],
        constants: &[(&str, f64)],
    ) -> Result<Self> {
        let device = &ctx.device;
        // Uniforms as read-only storage where the driver leaks on uniforms (`uniforms_leak`).
        let as_storage = ctx.uniforms_as_storage;
        // Checked here for a one-line error: an app's device may have wgpu's default 8.
        let storage = bindings
            .iter()
            .filter(|b| match b {
                Binding::Storage | Binding::StorageRead => true,
                Binding::Uniform => as_storage,
                Binding::TextureArray | Binding::Unused => false,
            })
            .count() as u32;
        let allowed = ctx.limits.max_storage_buffers_per_shader_stage;
        if storage > allowed {
            let why = if as_storage { " (its uniforms bound as storage on this driver)" } else { "" };
            return Err(Error::Unsupported {
                adapter: ctx.adapter.name.clone(),
                reason: format!(
                    "kernel '{label}' binds {storage} storage buffers{why}, the device allows {allowed} \
                     (max_storage_buffers_per_shader_stage; request the adapter's own limits)"
                ),
            });
        }
        let source = if as_storage {
            std::borrow::Cow::Owned(source.replace("var<uniform>", "var<storage, read>"))
        } else {
            std::borrow::Cow::Borrowed(source)
        };
        let slots: Vec<u32> = (0..bindings.len() as u32)
            .filter(|&i| !matches!(bindings[i as usize], Binding::Unused))
            .collect();
        let layout_entries: Vec<wgpu::BindGroupLayoutEntry> = slots
            .iter()
            .map(|&i| (i, &bindings[i as usize]))
            .map(|(i, b)| wgpu::BindGroupLayoutEntry {
                binding: i,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: match b {
                    Binding::Storage | Binding::StorageRead => wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Storage { read_only: matches!(b, Binding::StorageRead) },
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    Binding::Uniform if as_storage => wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Storage { read_only: true },
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    Binding::Uniform => wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    Binding::TextureArray => wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: false },
                        view_dimension: wgpu::TextureViewDimension::D2Array,
                        multisampled: false,
                    },
                    Binding::Unused => unreachable!("left out of the slots"),
                },
                count: None,
            })
            .collect();
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some(label),
            entries: &layout_entries,
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(label),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(label),
            source: wgpu::ShaderSource::Wgsl(source),
        });
        let pipelines = entries
            .iter()
            .map(|entry| {
                device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(&format!("{label}::{entry}")),
                    layout: Some(&pipeline_layout),
                    module: &module,
                    entry_point: Some(entry),
                    compilation_options: wgpu::PipelineCompilationOptions {
                        constants,
                        zero_initialize_workgroup_memory: false,
                    },
                    cache: None,
                })
            })
            .collect();
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Gpu(format!("building kernel '{label}': {e}")));
        }
        let entries = entries.iter().map(|e| e.to_string()).collect();
        Ok(Kernel { label: label.to_string(), layout, slots, entries, pipelines })
    }

    /// A bind group of `resources`, one per binding of `new`'s list that is not `Unused`, in
    /// index order (a variant built without some bindings takes fewer: a wrong count panics).
    pub fn bind(&self, ctx: &GpuContext, resources: &[wgpu::BindingResource<'_>]) -> wgpu::BindGroup {
        assert_eq!(
            resources.len(),
            self.slots.len(),
            "kernel '{}' (entry points {:?}) binds {} resources, given {}",
            self.label,
            self.entries,
            self.slots.len(),
            resources.len()
        );
        let entries: Vec<wgpu::BindGroupEntry> = self
            .slots
            .iter()
            .zip(resources)
            .map(|(&i, r)| wgpu::BindGroupEntry { binding: i, resource: r.clone() })
            .collect();
        ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(&self.label),
            layout: &self.layout,
            entries: &entries,
        })
    }

    /// The pipeline of entry point `entry` (its index in `new`'s list); a variant built
    /// without it panics, naming the kernel.
    fn pipeline(&self, entry: usize) -> &wgpu::ComputePipeline {
        self.pipelines.get(entry).unwrap_or_else(|| {
            panic!("kernel '{}' was built with entry points {:?}, not a #{entry}", self.label, self.entries)
        })
    }

    /// Records one dispatch of entry point `entry` (its index in `new`'s list) over `groups`
    /// workgroups, split over y above 32768 (kernels fold `workgroup_id.y` back with
    /// `GROUP_STRIDE`).
    pub fn dispatch(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        entry: usize,
        bind: &wgpu::BindGroup,
        groups: u32,
    ) {
        if groups == 0 {
            return;
        }
        pass.set_pipeline(self.pipeline(entry));
        pass.set_bind_group(0, bind, &[]);
        let (x, y) = split_groups(groups);
        pass.dispatch_workgroups(x, y, 1);
    }
}

impl Kernel {
    /// Records one dispatch of entry point `entry` whose workgroup grid the GPU wrote at
    /// byte `offset` of `args` (see `kernels::dispatch_args`).
    pub fn dispatch_indirect(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        entry: usize,
        bind: &wgpu::BindGroup,
        args: &wgpu::Buffer,
        offset: u64,
    ) {
        pass.set_pipeline(self.pipeline(entry));
        pass.set_bind_group(0, bind, &[]);
        pass.dispatch_workgroups_indirect(args, offset);
    }
}

/// Workgroup grid for `groups` linear workgroups: x at most 32768, so that `y * 32768 + x`
/// reaches every group (kernels use the same stride).
#[doc(hidden)]
pub fn split_groups(groups: u32) -> (u32, u32) {
    const X: u32 = 32768;
    if groups <= X {
        (groups, 1)
    } else {
        (X, groups.div_ceil(X))
    }
}
