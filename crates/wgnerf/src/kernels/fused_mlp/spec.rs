//! MLPs built from a spec: the parameter layout in the shared store, their initialisation,
//! and the WGSL of their fused kernels, generated per spec and buffer layout when the
//! pipelines are built (every layer unrolled, every width and offset a literal), so a driver
//! compiles straight-line code with constant trip counts.
//!
//! Kernel design (after tiny-cuda-nn's fully fused MLP): one workgroup runs the whole
//! network on `TILE` samples; invocation j owns neuron j and keeps its `TILE` outputs in
//! registers; a layer's input sits in workgroup memory as `[row][TILE]` (vec4 columns), so
//! every weight is read once per workgroup against broadcast activations. Narrow output
//! layers spread (output, 4 samples) pairs over all invocations instead. The weight
//! gradients are a split-K reduction over slices of `SLICE_ROWS` samples.

use std::fmt::Write as _;

use crate::error::{Error, Result};
use crate::kernels::dispatch_args::Count;

pub mod lanes;

/// How the fused kernels map work to invocations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MlpStyle {
    /// A neuron per invocation over tiles of `TILE` samples (tiny-cuda-nn's layout): for GPUs.
    Tiled,
    /// A sample per invocation, weights staged in workgroup memory (`lanes`): for CPU
    /// rasterizers, whose lanes are SIMD registers.
    Lanes,
}

impl MlpStyle {
    /// `Lanes` on a CPU rasterizer when all of `spec`'s weights fit its workgroup memory,
    /// else `Tiled`; the context's `mlp_lanes` forces one (for side-by-side benchmarks).
    pub fn pick(ctx: &crate::gpu::GpuContext, spec: &MlpSpec) -> Self {
        let fits = lanes::workgroup_bytes(spec) <= ctx.limits.max_compute_workgroup_storage_size;
        match ctx.mlp_lanes.unwrap_or(ctx.adapter.is_cpu()) {
            true if fits => MlpStyle::Lanes,
            _ => MlpStyle::Tiled,
        }
    }

    /// Samples one workgroup of the forward and backward kernels handles.
    pub fn group_samples(self) -> u32 {
        match self {
            MlpStyle::Tiled => TILE,
            MlpStyle::Lanes => lanes::LANES,
        }
    }

    /// Samples per split-K slice of the weight gradients.
    pub fn slice_rows(self) -> u32 {
        match self {
            MlpStyle::Tiled => SLICE_ROWS,
            MlpStyle::Lanes => lanes::SLICE_ROWS,
        }
    }

    /// Split-K slices for up to `max_samples` samples.
    pub fn slices(self, max_samples: u32) -> u32 {
        max_samples.div_ceil(self.slice_rows()).max(1)
    }

    /// Invocations per workgroup of the forward and backward kernels.
    pub fn workgroup_size(self, spec: &MlpSpec) -> u32 {
        match self {
            MlpStyle::Tiled => spec.workgroup_size(),
            MlpStyle::Lanes => lanes::LANES,
        }
    }

    /// Workgroup memory of the forward and backward kernels, in bytes.
    pub fn workgroup_bytes(self, spec: &MlpSpec, backward: bool) -> u32 {
        match (self, backward) {
            (MlpStyle::Tiled, false) => spec.forward_workgroup_bytes(),
            (MlpStyle::Tiled, true) => spec.backward_workgroup_bytes(),
            (MlpStyle::Lanes, _) => lanes::workgroup_bytes(spec),
        }
    }

    pub fn wgrad_tasks_per_slice(self, spec: &MlpSpec) -> u32 {
        match self {
            MlpStyle::Tiled => spec.wgrad_tasks_per_slice(),
            MlpStyle::Lanes => lanes::wgrad_tasks_per_slice(spec),
        }
    }

    pub fn forward_source(self, spec: &MlpSpec, io: &MlpIo, training: bool) -> String {
        match self {
            MlpStyle::Tiled => forward_source(spec, io, training),
            MlpStyle::Lanes => lanes::forward_source(spec, io, training),
        }
    }

    pub fn backward_source(self, spec: &MlpSpec, io: &MlpIo, grads: &GradIo) -> String {
        match self {
            MlpStyle::Tiled => backward_source(spec, io, grads),
            MlpStyle::Lanes => lanes::backward_source(spec, io, grads),
        }
    }

    pub fn weight_grad_source(
        self,
        spec: &MlpSpec,
        io: &MlpIo,
        max_samples: u32,
        write: GradWrite,
    ) -> String {
        match self {
            MlpStyle::Tiled => weight_grad_source(spec, io, max_samples, write),
            MlpStyle::Lanes => lanes::weight_grad_source(spec, io, max_samples, write),
        }
    }
}

/// Samples one workgroup of the forward and backward kernels handles.
pub const TILE: u32 = 32;
/// Samples per split-K slice of the weight gradients.
pub const SLICE_ROWS: u32 = 256;
/// The widest layer a generated MLP has: one invocation a neuron, at most 256 a workgroup.
pub const MAX_WIDTH: u32 = 256;
/// Inputs (k) and outputs (j) of one weight-gradient task: KB/4 vec4 accumulators in each
/// of JB invocations.
const KB: u32 = 32;
const JB: u32 = 64;
/// Samples staged in workgroup memory at a time by the weight-gradient task.
const RB: u32 = 32;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutActivation {
    None,
    Sigmoid,
}

/// A fully connected network: `n_in` inputs, ReLU hidden layers of widths `hidden`, `n_out`
/// outputs with `out_activation`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MlpSpec {
    pub n_in: u32,
    pub hidden: Vec<u32>,
    pub n_out: u32,
    /// The network input is concatenated again before hidden layer `skip` (0-based, ≥ 1):
    /// that layer's input is `[h_{skip-1} ++ x]` (the seed field's density MLP has `Some(2)`).
    pub skip: Option<usize>,
    pub out_activation: OutActivation,
    pub bias: bool,
}

/// One layer's shape and where its tensors sit relative to the MLP's block of the store.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LayerShape {
    pub fan_in: u32,
    pub fan_out: u32,
    /// `[fan_in][fan_out]` row-major (row k = input k's weights).
    pub w_off: u32,
    /// `fan_out` biases (meaningful only with `bias`).
    pub b_off: u32,
    /// Rows of the input that come from the previous layer's output (all but the network
    /// input, which follows them on the skip layer and makes up layer 0's input).
    pub n_prev: u32,
}

/// A column range of row-major per-sample data: column `col` of rows of `stride` floats.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Cols {
    pub col: u32,
    pub stride: u32,
}

/// Where a kernel finds its data: the MLP's block in the parameter store, the input columns
/// and the output columns, and which batch count sizes it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MlpIo {
    /// First float of the MLP's block in `params` (and `grad`).
    pub offset: u32,
    pub x: Cols,
    pub y: Cols,
    /// `Count::Samples` (training, rendering) or `Count::Points` (occupancy updates).
    pub count: Count,
}

/// A source of output gradients: `width` columns at `at`, added to outputs `[out, out + width)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DySource {
    pub at: Cols,
    pub out: u32,
    pub width: u32,
}

/// How the weight gradients' reduce writes the gradient store.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GradWrite {
    /// `grad = sum`: one pass makes the step's gradient (ngp).
    Overwrite,
    /// `grad += sum`: a step cut into chunks adds them up (seed; the optimizer zeroes it).
    Add,
}

/// The backward pass's gradient wiring: the output gradient is `dy_a` plus `dy_b` (a single
/// column) where they cover an output, 0 elsewhere; the input gradient of the first `n_dx`
/// inputs goes to `dx` (none for 0).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GradIo {
    pub dy_a: DySource,
    pub dy_b: Option<DySource>,
    pub dx: Cols,
    pub n_dx: u32,
}

impl GradIo {
    /// The sources must land on outputs, `dy_b` be one column and `dx` cover inputs only.
    pub fn validate(&self, spec: &MlpSpec) -> Result<()> {
        let a = self.dy_a;
        let b_ok = self.dy_b.is_none_or(|b| b.width == 1 && b.out < spec.n_out);
        if a.out + a.width > spec.n_out || !b_ok || self.n_dx > spec.n_in {
            return Err(Error::config(format!("MLP gradient wiring {self:?} does not fit {spec:?}")));
        }
        Ok(())
    }
}

impl MlpSpec {
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::config(format!("MLP {self:?}: {m}")));
        if self.n_in == 0 || self.n_out == 0 || self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad("needs inputs, outputs and at least one hidden layer, none empty".into());
        }
        if let Some(s) = self.skip {
            if s == 0 || s >= self.hidden.len() {
                return bad(format!("skip {s} must name a hidden layer after the first"));
            }
        }
        if self.workgroup_size() > MAX_WIDTH {
            return bad(format!("layers wider than {MAX_WIDTH} need more than {MAX_WIDTH} invocations"));
        }
        Ok(())
    }

    pub fn layers(&self) -> Vec<LayerShape> {
        let mut out = Vec::new();
        let mut off = 0;
        for l in 0..=self.hidden.len() {
            let fan_out = self.hidden.get(l).copied().unwrap_or(self.n_out);
            let n_prev = if l == 0 { 0 } else { self.hidden[l - 1] };
            let fan_in = if l == 0 || self.skip == Some(l) { n_prev + self.n_in } else { n_prev };
            let w_off = off;
            let b_off = w_off + fan_in * fan_out;
            off = b_off + if self.bias { fan_out } else { 0 };
            out.push(LayerShape { fan_in, fan_out, w_off, b_off, n_prev });
        }
        out
    }

    pub fn n_params(&self) -> u32 {
        self.layers().iter().map(|l| l.fan_in * l.fan_out + if self.bias { l.fan_out } else { 0 }).sum()
    }

    /// (name, shape, offset relative to the block) of every tensor, in store order.
    pub fn tensors(&self) -> Vec<(String, Vec<u32>, u32)> {
        let mut out = Vec::new();
        for (i, l) in self.layers().iter().enumerate() {
            out.push((format!("l{}/w", i + 1), vec![l.fan_in, l.fan_out], l.w_off));
            if self.bias {
                out.push((format!("l{}/b", i + 1), vec![l.fan_out], l.b_off));
            }
        }
        out
    }

    /// Glorot-uniform weights and zero biases into `block` (`n_params` floats).
    pub fn init(&self, block: &mut [f32], seed: u64) {
        assert_eq!(block.len(), self.n_params() as usize, "MLP parameter block size");
        let mut rng = crate::rng::SplitMix64::new(seed);
        for l in self.layers() {
            let lim = (6.0 / (l.fan_in + l.fan_out) as f64).sqrt();
            for w in &mut block[l.w_off as usize..l.b_off as usize] {
                *w = ((rng.next_f64() * 2.0 - 1.0) * lim) as f32;
            }
            if self.bias {
                block[l.b_off as usize..][..l.fan_out as usize].fill(0.0);
            }
        }
    }

    /// FLOPs of one sample's forward pass (2 per multiply-add); the backward and the weight
    /// gradients cost about as much each.
    pub fn forward_flops(&self) -> u64 {
        self.layers().iter().map(|l| 2 * l.fan_in as u64 * l.fan_out as u64).sum()
    }

    /// Floats per sample of `acts`: every hidden layer's ReLU output, in layer order.
    pub fn acts_width(&self) -> u32 {
        self.hidden.iter().sum()
    }

    /// Floats per sample of `dz`: every layer's pre-activation gradient, in layer order, padded
    /// with zeros to whole quads so that kernels may read a row four floats at a time.
    pub fn dz_width(&self) -> u32 {
        (self.acts_width() + self.n_out).next_multiple_of(4)
    }

    /// Invocations per workgroup of the forward and backward kernels: the widest layer.
    pub fn workgroup_size(&self) -> u32 {
        self.hidden.iter().copied().chain([self.n_out]).max().unwrap_or(1).next_multiple_of(8)
    }

    fn act_col(&self, hidden_layer: usize) -> u32 {
        self.hidden[..hidden_layer].iter().sum()
    }

    /// Whether output layer neurons each get an invocation (else (output, 4 samples) pairs
    /// are spread over the workgroup).
    fn out_per_neuron(&self) -> bool {
        2 * self.n_out > self.workgroup_size()
    }

    fn forward_rows(&self) -> u32 {
        self.layers().iter().map(|l| l.fan_in).max().unwrap_or(1)
    }

    fn backward_rows(&self) -> u32 {
        self.layers().iter().map(|l| l.fan_out).max().unwrap_or(1)
    }

    /// Workgroup memory of the forward kernel, in bytes.
    pub fn forward_workgroup_bytes(&self) -> u32 {
        self.forward_rows() * TILE * 4
    }

    pub fn backward_workgroup_bytes(&self) -> u32 {
        self.backward_rows() * TILE * 4
    }

    /// Split-K slices for up to `max_samples` samples.
    pub fn slices(max_samples: u32) -> u32 {
        max_samples.div_ceil(SLICE_ROWS).max(1)
    }

    /// Weight-gradient tasks per slice, each (layer, source part, k block of `kb`, j block of
    /// `jb`).
    fn wgrad_tasks(&self, kb: u32, jb: u32) -> Vec<WgradTask> {
        let mut out = Vec::new();
        for (li, l) in self.layers().iter().enumerate() {
            // Inputs [0, n_prev) come from acts, the rest from x; blocks stay inside one part.
            let parts = [(false, 0, l.n_prev), (true, l.n_prev, l.fan_in)];
            for (from_x, start, end) in parts {
                for k0 in (start..end).step_by(kb as usize) {
                    for j0 in (0..l.fan_out).step_by(jb as usize) {
                        let col = if from_x { k0 - start } else { self.act_col(li - 1) + k0 };
                        out.push(WgradTask {
                            from_x,
                            col,
                            k_len: (end - k0).min(kb),
                            dz_col: self.dz_col(li) + j0,
                            j_len: (l.fan_out - j0).min(jb),
                            w_dst: l.w_off + k0 * l.fan_out + j0,
                            w_row: l.fan_out,
                            b_dst: (self.bias && k0 == 0).then_some(l.b_off + j0),
                        });
                    }
                }
            }
        }
        out
    }

    /// Workgroups of the weight-gradient partial sums per slice.
    pub fn wgrad_tasks_per_slice(&self) -> u32 {
        self.wgrad_tasks(KB, JB).len() as u32
    }

    fn dz_col(&self, layer: usize) -> u32 {
        self.hidden[..layer.min(self.hidden.len())].iter().sum()
    }
}

#[derive(Clone, Copy, Debug)]
struct WgradTask {
    from_x: bool,
    col: u32,
    k_len: u32,
    dz_col: u32,
    j_len: u32,
    w_dst: u32,
    w_row: u32,
    b_dst: Option<u32>,
}

/// The WGSL of a weight-gradient task's constants: inputs [col, col + k_len) of x or acts
/// against dz columns [dz_col, dz_col + j_len) of one slice, written to the slice's partials
/// at w_dst (rows of w_row) and b_dst (has_b).
const TASK_STRUCT: &str = "struct Task {
    from_x: bool,
    col: u32,
    k_len: u32,
    dz_col: u32,
    j_len: u32,
    w_dst: u32,
    w_row: u32,
    has_b: bool,
    b_dst: u32,
}
";

/// The `partial_sums` entry point (workgroups of `wg`) up to its task's body: workgroup g
/// takes slice g / tasks (of `slice_rows` samples, `[slice_start, row_end)`; slices at or past
/// the batch's count, capped at `cap`, return at once) and sets `p` to task g % tasks (the
/// task's constants only: its body is compiled once).
fn partial_sums_head(s: &mut String, tasks: &[WgradTask], wg: u32, count: Count, slice_rows: u32, cap: u32) {
    let _ = writeln!(
        s,
        "@compute @workgroup_size({wg})
fn partial_sums(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) t: u32) {{
    let g = group_index(wid);
    let slice = g / {nt}u;
    let n = min(batch.{cf}, {cap}u);
    if (slice * {slice_rows}u >= n) {{
        return;
    }}
    let row_end = min((slice + 1u) * {slice_rows}u, n);
    var p: Task;
    switch (g % {nt}u) {{",
        nt = tasks.len(),
        cf = count_field(count),
    );
    for (i, tk) in tasks.iter().enumerate() {
        let _ = writeln!(
            s,
            "        case {i}u: {{
            p = Task({}, {}u, {}u, {}u, {}u, {}u, {}u, {}, {}u);
        }}",
            tk.from_x,
            tk.col,
            tk.k_len,
            tk.dz_col,
            tk.j_len,
            tk.w_dst,
            tk.w_row,
            tk.b_dst.is_some(),
            tk.b_dst.unwrap_or(0)
        );
    }
    s.push_str("        default: {}\n    }\n");
}

fn count_field(c: Count) -> &'static str {
    match c {
        Count::Rays => "n_rays",
        Count::Samples => "n_samples",
        Count::Points => "n_points",
    }
}

fn header(out: &mut String, what: &str, spec: &MlpSpec) {
    let _ = writeln!(out, "// Generated by wgnerf::mlp ({what}) for {spec:?}.");
    let _ = writeln!(out, "const TILE: u32 = {TILE}u;\nconst TQ: u32 = {}u;", TILE / 4);
}

fn storage(out: &mut String, binding: usize, name: &str, write: bool, ty: &str) {
    let access = if write { "read_write" } else { "read" };
    let _ = writeln!(out, "@group(0) @binding({binding}) var<storage, {access}> {name}: {ty};");
}

/// The forward kernels' bindings, both styles: batch, params, x, y, then acts when training,
/// with the element types `types` of x, y and acts.
fn forward_bindings(s: &mut String, training: bool, types: [&str; 3]) {
    storage(s, 0, "batch", false, "Batch");
    storage(s, 1, "params", false, "array<f32>");
    storage(s, 2, "x", false, types[0]);
    storage(s, 3, "y", true, types[1]);
    if training {
        storage(s, 4, "acts", true, types[2]);
    }
}

/// The weight-gradient kernels' bindings, both styles: batch, x, acts, dz, partials, grad.
fn weight_grad_bindings(s: &mut String, quads: [bool; 3]) {
    storage(s, 0, "batch", false, "Batch");
    for (i, (name, q)) in ["x", "acts", "dz"].into_iter().zip(quads).enumerate() {
        storage(s, i + 1, name, false, if q { "array<vec4<f32>>" } else { "array<f32>" });
    }
    storage(s, 4, "partials", true, "array<f32>");
    storage(s, 5, "grad", true, "array<f32>");
}

/// The forward kernel (entry point `forward`); `training` also writes `acts`. Bindings:
/// batch, params, x, y, then acts when training.
pub fn forward_source(spec: &MlpSpec, io: &MlpIo, training: bool) -> String {
    let wg = spec.workgroup_size();
    let layers = spec.layers();
    let n_hidden = spec.hidden.len();
    let p = io.offset;
    let mut s = String::from("#import groups\n#import batch\n");
    header(&mut s, if training { "forward, training" } else { "forward, inference" }, spec);
    forward_bindings(&mut s, training, ["array<f32>"; 3]);
    let _ = writeln!(s, "var<workgroup> tile: array<vec4<f32>, {}u>;", spec.forward_rows() * TILE / 4);
    // Network input columns into tile rows row0.. (coalesced along the input row).
    let _ = writeln!(
        s,
        "fn load_x(first: u32, n: u32, row0: u32, t: u32) {{
    for (var i = t; i < {ni}u * TILE; i += {wg}u) {{
        let r = i / {ni}u;
        let k = i % {ni}u;
        var v = 0.0;
        if (first + r < n) {{
            v = x[(first + r) * {xs}u + {xc}u + k];
        }}
        tile[(row0 + k) * TQ + r / 4u][r % 4u] = v;
    }}
}}",
        ni = spec.n_in,
        xs = io.x.stride,
        xc = io.x.col
    );
    let act = match spec.out_activation {
        OutActivation::None => "z",
        OutActivation::Sigmoid => "1.0 / (1.0 + exp(-z))",
    };
    let _ = writeln!(s, "fn out_act(z: vec4<f32>) -> vec4<f32> {{\n    return {act};\n}}");
    for (li, l) in layers.iter().enumerate() {
        let bias = if spec.bias {
            format!("vec4<f32>(params[{}u + j])", p + l.b_off)
        } else {
            "vec4<f32>(0.0)".into()
        };
        // bias[j] + sum_k W[k][j] * tile[k][*]
        let _ = writeln!(
            s,
            "fn matvec{li}(j: u32) -> array<vec4<f32>, TQ> {{
    var acc: array<vec4<f32>, TQ>;
    let b = {bias};
    for (var q = 0u; q < TQ; q++) {{
        acc[q] = b;
    }}
    for (var k = 0u; k < {fi}u; k++) {{
        let w = vec4<f32>(params[{w}u + k * {fo}u + j]);
        for (var q = 0u; q < TQ; q++) {{
            acc[q] = fma(w, tile[k * TQ + q], acc[q]);
        }}
    }}
    return acc;
}}",
            fi = l.fan_in,
            fo = l.fan_out,
            w = p + l.w_off
        );
    }
    let store_acts = if training {
        format!(
            "    for (var r = 0u; r < TILE; r++) {{
        if (first + r < n) {{
            acts[(first + r) * {aw}u + col + j] = h[r / 4u][r % 4u];
        }}
    }}",
            aw = spec.acts_width()
        )
    } else {
        String::new()
    };
    let _ = writeln!(
        s,
        "// Neuron j's ReLU outputs into tile row j and, when training, into acts.
fn store(h: array<vec4<f32>, TQ>, j: u32, col: u32, first: u32, n: u32) {{
    for (var q = 0u; q < TQ; q++) {{
        tile[j * TQ + q] = h[q];
    }}
{store_acts}
}}"
    );
    let _ = writeln!(
        s,
        "@compute @workgroup_size({wg})
fn forward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) t: u32) {{
    let first = group_index(wid) * TILE;
    let n = batch.{};
    load_x(first, n, 0u, t);
    workgroupBarrier();",
        count_field(io.count)
    );
    for (li, &w) in spec.hidden.iter().enumerate() {
        let guard = if w < wg { format!("if (t < {w}u) ") } else { String::new() };
        let _ = writeln!(
            s,
            "    var h{li}: array<vec4<f32>, TQ>;
    {guard}{{
        let z = matvec{li}(t);
        for (var q = 0u; q < TQ; q++) {{
            h{li}[q] = max(z[q], vec4<f32>(0.0));
        }}
    }}
    workgroupBarrier();
    {guard}{{
        store(h{li}, t, {col}u, first, n);
    }}",
            col = spec.act_col(li)
        );
        if spec.skip == Some(li + 1) {
            let _ = writeln!(s, "    load_x(first, n, {w}u, t);");
        }
        let _ = writeln!(s, "    workgroupBarrier();");
    }
    let (ys, yc, no) = (io.y.stride, io.y.col, spec.n_out);
    if spec.out_per_neuron() {
        let guard = if no < wg { format!("if (t < {no}u) ") } else { String::new() };
        let _ = writeln!(
            s,
            "    {guard}{{
        let z = matvec{n_hidden}(t);
        for (var q = 0u; q < TQ; q++) {{
            let o = out_act(z[q]);
            for (var e = 0u; e < 4u; e++) {{
                let r = first + q * 4u + e;
                if (r < n) {{
                    y[r * {ys}u + {yc}u + t] = o[e];
                }}
            }}
        }}
    }}
}}"
        );
    } else {
        let l = layers[n_hidden];
        let bias = if spec.bias {
            format!("vec4<f32>(params[{}u + c])", p + l.b_off)
        } else {
            "vec4<f32>(0.0)".into()
        };
        let _ = writeln!(
            s,
            "    // (output c, samples 4q..4q+4) pairs over the workgroup: the layer is too narrow
    // to give every invocation a neuron.
    for (var i = t; i < {no}u * TQ; i += {wg}u) {{
        let c = i % {no}u;
        let q = i / {no}u;
        var z = {bias};
        for (var k = 0u; k < {fi}u; k++) {{
            z = fma(vec4<f32>(params[{w}u + k * {no}u + c]), tile[k * TQ + q], z);
        }}
        let o = out_act(z);
        for (var e = 0u; e < 4u; e++) {{
            let r = first + q * 4u + e;
            if (r < n) {{
                y[r * {ys}u + {yc}u + c] = o[e];
            }}
        }}
    }}
}}",
            fi = l.fan_in,
            w = p + l.w_off
        );
    }
    crate::shaders::compose("generated MLP forward", &s)
}

/// The bindings of the backward kernel, in order (optional ones only when used).
pub fn backward_bindings(spec: &MlpSpec, grads: &GradIo) -> Vec<&'static str> {
    let mut b = vec!["batch", "params", "acts"];
    if spec.out_activation == OutActivation::Sigmoid {
        b.push("y");
    }
    b.push("dy_a");
    if grads.dy_b.is_some() {
        b.push("dy_b");
    }
    b.push("dz");
    if grads.n_dx > 0 {
        b.push("dx");
    }
    b
}

/// The backward kernel (entry point `backward`): from the output gradient to every layer's
/// pre-activation gradient (`dz`) and the input gradient (`dx`). Bindings:
/// `backward_bindings`.
pub fn backward_source(spec: &MlpSpec, io: &MlpIo, grads: &GradIo) -> String {
    let wg = spec.workgroup_size();
    let layers = spec.layers();
    let n_hidden = spec.hidden.len();
    let p = io.offset;
    let (aw, dw, no) = (spec.acts_width(), spec.dz_width(), spec.n_out);
    let mut s = String::from("#import groups\n#import batch\n");
    header(&mut s, "backward", spec);
    for (i, name) in backward_bindings(spec, grads).iter().enumerate() {
        match *name {
            "batch" => storage(&mut s, i, name, false, "Batch"),
            "dz" | "dx" => storage(&mut s, i, name, true, "array<f32>"),
            _ => storage(&mut s, i, name, false, "array<f32>"),
        }
    }
    let _ = writeln!(s, "var<workgroup> tile: array<vec4<f32>, {}u>;", spec.backward_rows() * TILE / 4);
    for (li, l) in layers.iter().enumerate().skip(usize::from(grads.n_dx == 0)) {
        // sum_j W[k][j] * tile[j][*] (row k of W is contiguous)
        let _ = writeln!(
            s,
            "fn matvec_t{li}(k: u32) -> array<vec4<f32>, TQ> {{
    var acc: array<vec4<f32>, TQ>;
    for (var j = 0u; j < {fo}u; j++) {{
        let w = vec4<f32>(params[{w}u + k * {fo}u + j]);
        for (var q = 0u; q < TQ; q++) {{
            acc[q] = fma(w, tile[j * TQ + q], acc[q]);
        }}
    }}
    return acc;
}}",
            fo = l.fan_out,
            w = p + l.w_off
        );
    }
    let _ = writeln!(
        s,
        "// Zero the gradient where neuron k's forward ReLU output was not positive.
fn relu_mask(g: array<vec4<f32>, TQ>, k: u32, col: u32, first: u32, n: u32) -> array<vec4<f32>, TQ> {{
    var m = g;
    for (var r = 0u; r < TILE; r++) {{
        var h = 0.0;
        if (first + r < n) {{
            h = acts[(first + r) * {aw}u + col + k];
        }}
        if (!(h > 0.0)) {{
            m[r / 4u][r % 4u] = 0.0;
        }}
    }}
    return m;
}}
fn store_dz(g: array<vec4<f32>, TQ>, k: u32, col: u32, first: u32, n: u32) {{
    for (var q = 0u; q < TQ; q++) {{
        tile[k * TQ + q] = g[q];
    }}
    for (var r = 0u; r < TILE; r++) {{
        if (first + r < n) {{
            dz[(first + r) * {dw}u + col + k] = g[r / 4u][r % 4u];
        }}
    }}
}}"
    );
    if grads.n_dx > 0 {
        let _ = writeln!(
            s,
            "// Input column k's gradient; `add` adds it to what the skip layer wrote (the same
// invocation wrote it, so no barrier is needed).
fn write_dx(g: array<vec4<f32>, TQ>, k: u32, first: u32, n: u32, add: bool) {{
    for (var r = 0u; r < TILE; r++) {{
        let s = first + r;
        if (s < n) {{
            let i = s * {st}u + {col}u + k;
            var v = g[r / 4u][r % 4u];
            if (add) {{
                v += dx[i];
            }}
            dx[i] = v;
        }}
    }}
}}",
            st = grads.dx.stride,
            col = grads.dx.col
        );
    }
    let a = grads.dy_a;
    let mut dy = format!(
        "if (c >= {o}u && c < {e}u) {{
                g += dy_a[s * {st}u + {col}u + c - {o}u];
            }}",
        o = a.out,
        e = a.out + a.width,
        st = a.at.stride,
        col = a.at.col
    );
    if let Some(b) = grads.dy_b {
        let _ = write!(
            dy,
            "
            if (c == {o}u) {{
                g += dy_b[s * {st}u + {col}u];
            }}",
            o = b.out,
            st = b.at.stride,
            col = b.at.col
        );
    }
    if spec.out_activation == OutActivation::Sigmoid {
        let _ = write!(
            dy,
            "
            let o = y[s * {}u + {}u + c];
            g *= o * (1.0 - o);",
            io.y.stride, io.y.col
        );
    }
    // The row's padding past the outputs, zeroed: it is read (and ignored) a quad at a time.
    let pad = dw - aw - no;
    let zero_pad = if pad == 0 {
        String::new()
    } else {
        format!(
            "    for (var i = t; i < {pad}u * TILE; i += {wg}u) {{
        let s = first + i / {pad}u;
        if (s < n) {{
            dz[s * {dw}u + {}u + i % {pad}u] = 0.0;
        }}
    }}
",
            aw + no
        )
    };
    let _ = writeln!(
        s,
        "@compute @workgroup_size({wg})
fn backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) t: u32) {{
    let first = group_index(wid) * TILE;
    let n = batch.{cf};
    // Output gradient: the sum of the sources, through the output activation.
    for (var i = t; i < {no}u * TILE; i += {wg}u) {{
        let c = i % {no}u;
        let r = i / {no}u;
        let s = first + r;
        var g = 0.0;
        if (s < n) {{
            {dy}
            dz[s * {dw}u + {dc}u + c] = g;
        }}
        tile[c * TQ + r / 4u][r % 4u] = g;
    }}
{zero_pad}    workgroupBarrier();",
        cf = count_field(io.count),
        dc = spec.dz_col(n_hidden),
    );
    for li in (1..=n_hidden).rev() {
        let l = layers[li];
        let h = l.n_prev;
        let guard = if h < wg { format!("if (t < {h}u) ") } else { String::new() };
        let _ = writeln!(
            s,
            "    var g{li}: array<vec4<f32>, TQ>;
    {guard}{{
        g{li} = relu_mask(matvec_t{li}(t), t, {ac}u, first, n);
    }}",
            ac = spec.act_col(li - 1)
        );
        if spec.skip == Some(li) && grads.n_dx > 0 {
            let _ = writeln!(
                s,
                "    for (var k = t; k < {nd}u; k += {wg}u) {{
        write_dx(matvec_t{li}({h}u + k), k, first, n, false);
    }}",
                nd = grads.n_dx
            );
        }
        let _ = writeln!(
            s,
            "    workgroupBarrier();
    {guard}{{
        store_dz(g{li}, t, {dc}u, first, n);
    }}
    workgroupBarrier();",
            dc = spec.dz_col(li - 1)
        );
    }
    if grads.n_dx > 0 {
        let _ = writeln!(
            s,
            "    for (var k = t; k < {nd}u; k += {wg}u) {{
        write_dx(matvec_t0(k), k, first, n, {add});
    }}",
            nd = grads.n_dx,
            add = spec.skip.is_some()
        );
    }
    s.push_str("}\n");
    crate::shaders::compose("generated MLP backward", &s)
}

/// The weight-gradient kernels: `partial_sums` (one workgroup per (slice, task); slices at or
/// past the batch's samples return at once) and `reduce` (writes `grad[offset ..
/// offset + n_params)` with the sum of the live slices, or adds it, as `write` says). Bindings: batch, x, acts, dz,
/// partials (`[slice][n_params]`), grad.
pub fn weight_grad_source(spec: &MlpSpec, io: &MlpIo, max_samples: u32, write: GradWrite) -> String {
    let tasks = spec.wgrad_tasks(KB, JB);
    let np = spec.n_params();
    let mut s = String::from("#import groups\n#import batch\n");
    header(&mut s, "weight gradients", spec);
    weight_grad_bindings(&mut s, [false; 3]);
    let kq = KB / 4;
    let blocks = SLICE_ROWS / RB;
    let _ = writeln!(
        s,
        "const KQ: u32 = {kq}u;
const RB: u32 = {RB}u;
var<workgroup> xs: array<vec4<f32>, {xs_len}u>; // [row][k]

// Rows [base, base + rows) of the task's inputs, columns [col, col + len) of x or acts,
// into xs (zeros past them), coalesced along the rows.
fn stage(from_x: bool, base: u32, rows: u32, col: u32, len: u32, t: u32) {{
    for (var e = t; e < RB * {KB}u; e += {JB}u) {{
        let r = e / {KB}u;
        let k = e % {KB}u;
        var v = 0.0;
        if (r < rows && k < len) {{
            if (from_x) {{
                v = x[(base + r) * {xst}u + {xc}u + col + k];
            }} else {{
                v = acts[(base + r) * {aw}u + col + k];
            }}
        }}
        xs[r * KQ + k / 4u][k % 4u] = v;
    }}
}}

struct Acc {{
    w: array<vec4<f32>, KQ>,
    b: f32,
}}

// Block b of the slice: stage its inputs, then add x[r][k] * dz[r][j] over its rows.
fn block(b: u32, slice: u32, row_end: u32, from_x: bool, col: u32, len: u32, dz_col: u32,
         live: bool, t: u32, acc: ptr<function, Acc>) {{
    let base = slice * {SLICE_ROWS}u + b * RB;
    if (base < row_end) {{
        let rows = min(RB, row_end - base);
        stage(from_x, base, rows, col, len, t);
        workgroupBarrier();
        if (live) {{
            for (var r = 0u; r < rows; r++) {{
                let g = dz[(base + r) * {dw}u + dz_col + t];
                for (var q = 0u; q < KQ; q++) {{
                    (*acc).w[q] = fma(vec4<f32>(g), xs[r * KQ + q], (*acc).w[q]);
                }}
                (*acc).b += g;
            }}
        }}
        workgroupBarrier();
    }}
}}

{task_struct}
fn task(slice: u32, row_end: u32, t: u32, p: Task) {{
    let live = t < p.j_len;
    var acc: Acc;",
        xs_len = RB * kq,
        task_struct = TASK_STRUCT,
        xst = io.x.stride,
        xc = io.x.col,
        aw = spec.acts_width(),
        dw = spec.dz_width()
    );
    // Unrolled: a loop around barriers costs lavapipe half its speed.
    for b in 0..blocks {
        let _ = writeln!(
            s,
            "    block({b}u, slice, row_end, p.from_x, p.col, p.k_len, p.dz_col, live, t, &acc);"
        );
    }
    let _ = writeln!(
        s,
        "    if (!live) {{
        return;
    }}
    let dst = slice * {np}u;
    for (var k = 0u; k < p.k_len; k++) {{
        partials[dst + p.w_dst + k * p.w_row + t] = acc.w[k / 4u][k % 4u];
    }}
    if (p.has_b) {{
        partials[dst + p.b_dst + t] = acc.b;
    }}
}}"
    );
    partial_sums_head(&mut s, &tasks, JB, io.count, SLICE_ROWS, MlpSpec::slices(max_samples) * SLICE_ROWS);
    let _ = writeln!(
        s,
        "    task(slice, row_end, t, p);
}}"
    );
    reduce_entry(&mut s, io, np, SLICE_ROWS, MlpSpec::slices(max_samples) * SLICE_ROWS, write);
    crate::shaders::compose("generated MLP weight gradients", &s)
}

/// The `reduce` entry point of the weight gradients: writes (`write`) `grad[offset .. offset +
/// np)` with the sum of the live slices (of `slice_rows` samples, `cap` at most) of `partials`.
fn reduce_entry(s: &mut String, io: &MlpIo, np: u32, slice_rows: u32, cap: u32, write: GradWrite) {
    let _ = writeln!(
        s,
        "@compute @workgroup_size(256)
fn reduce(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) t: u32) {{
    let p = group_index(wid) * 256u + t;
    if (p >= {np}u) {{
        return;
    }}
    let live = (min(batch.{cf}, {cap}u) + {slice_rows}u - 1u) / {slice_rows}u;
    var sum = 0.0;
    for (var s = 0u; s < live; s++) {{
        sum += partials[s * {np}u + p];
    }}
    grad[{off}u + p] {op} sum;
}}",
        cf = count_field(io.count),
        off = io.offset,
        op = match write {
            GradWrite::Overwrite => "=",
            GradWrite::Add => "+=",
        }
    );
}
