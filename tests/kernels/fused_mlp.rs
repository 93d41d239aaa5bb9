use wgnerf::cpu::fused_mlp as reference;
use wgnerf::kernels::dispatch_args::{Count, DispatchArgs};
use wgnerf::kernels::fused_mlp::spec::{
    lanes, Cols, DySource, GradIo, GradWrite, MlpIo, MlpSpec, MlpStyle, OutActivation,
};
use wgnerf::kernels::fused_mlp::{
    BackwardBuffers, ForwardBuffers, FusedBackward, FusedForward, FusedWeightGrad, WeightGradBuffers,
};
use wgnerf::kernels::BatchGpu;
use wgnerf::rng::SplitMix64;
use wgnerf_tests::{
    as_f32, assert_close, assert_close_to_scale, ctx, norm_rel_err, rng, rounded, run, uniform,
};

/// Every supported spec with the input columns whose gradient the test asks for.
fn cases() -> Vec<(MlpSpec, u32)> {
    let small = MlpSpec {
        n_in: 5,
        hidden: vec![8],
        n_out: 2,
        skip: None,
        out_activation: OutActivation::Sigmoid,
        bias: true,
    };
    vec![
        (wgnerf_tests::ngp_mlps().0, 32),
        (wgnerf_tests::ngp_mlps().1, 16),
        (seed_field().density, 33),
        (seed_field().colour, 128),
        (small, 0),
    ]
}

/// The styles `spec` can be built in on this adapter: tiled always, lanes where its weights
/// fit workgroup memory.
fn styles(spec: &MlpSpec) -> Vec<MlpStyle> {
    let fits = lanes::workgroup_bytes(spec) <= ctx().limits.max_compute_workgroup_storage_size;
    let mut v = vec![MlpStyle::Tiled];
    if fits {
        v.push(MlpStyle::Lanes);
    }
    v
}

/// Rows of `stride` floats, random everywhere (so reads outside the named columns show).
fn rows(r: &mut SplitMix64, n: usize, stride: u32) -> Vec<f64> {
    rounded(&uniform(r, n * stride as usize, -1.0, 1.0))
}

fn columns(data: &[f64], n: usize, at: Cols, width: u32) -> Vec<f64> {
    (0..n)
        .flat_map(|s| (0..width).map(move |c| data[s * at.stride as usize + (at.col + c) as usize]))
        .collect()
}

fn columns_f32(data: &[f32], n: usize, at: Cols, width: u32) -> Vec<f32> {
    (0..n)
        .flat_map(|s| (0..width).map(move |c| data[s * at.stride as usize + (at.col + c) as usize]))
        .collect()
}

/// Refuses a write outside rows' `width` columns at `at` (the buffer was poisoned with NaN):
/// a store past a partial quad would clobber the columns beside it in a shared buffer.
fn assert_only_columns(what: &str, data: &[f32], at: Cols, width: u32) {
    let stride = at.stride as usize;
    let inside = |i: usize| (at.col as usize..(at.col + width) as usize).contains(&(i % stride));
    let outside = data.iter().enumerate().filter(|(i, v)| !inside(*i) && !v.is_nan()).count();
    assert_eq!(outside, 0, "{what}: {outside} floats written outside the columns {at:?} width {width}");
}

/// Where a setup's rows lie: everything strided and offset differently, at odd columns (the
/// kernels' scalar loads and stores) or at columns and strides in whole quads (their quad
/// ones, which read the floats past a partial last quad and ignore them).
#[derive(Clone, Copy, Debug)]
enum Layout {
    Odd,
    Quads,
}

impl Layout {
    /// Columns for `width` floats: after `before` others, then `after` more.
    fn cols(self, width: u32, before: u32, after: u32) -> Cols {
        match self {
            Layout::Odd => Cols { col: before, stride: before + width + after },
            Layout::Quads => {
                Cols { col: 4 * before, stride: 4 * before + width.next_multiple_of(4) + 4 * after }
            }
        }
    }
}

/// The samples of dense `x` with a hidden pre-activation below 1e-4 of the magnitude of its
/// terms (the GPU's error in the activations reached 3e-7 of it over 10 runs of every spec).
fn near_kink(spec: &MlpSpec, params: &[f64], x: &[f64]) -> Vec<usize> {
    let aw = spec.acts_width() as usize;
    let mut samples: Vec<usize> = reference::forward_with_pre_activations(spec, params, x)
        .near_kinks(1e-4)
        .iter()
        .map(|j| j / aw)
        .collect();
    samples.dedup();
    samples
}

/// One spec's buffers and wiring.
struct Setup {
    spec: MlpSpec,
    n: usize,
    io: MlpIo,
    grads: GradIo,
    store: Vec<f64>,
    x: Vec<f64>,
    dy_a: Vec<f64>,
    dy_b: Vec<f64>,
}

impl Setup {
    fn new(r: &mut SplitMix64, spec: MlpSpec, n_dx: u32, n: usize, layout: Layout) -> Self {
        let np = spec.n_params() as usize;
        let offset = 7;
        let mut block = vec![0.0f32; np];
        spec.init(&mut block, r.next_u64());
        let mut store: Vec<f64> = rows(r, 1, (offset + np + 5) as u32);
        for (i, w) in block.iter().enumerate() {
            store[offset + i] = *w as f64;
        }
        // Random biases: init leaves them zero, which would hide a wrong bias path.
        for (name, shape, off) in spec.tensors() {
            if name.ends_with("/b") {
                for j in 0..shape[0] as usize {
                    store[offset + off as usize + j] = r.range(-0.3, 0.3) as f32 as f64;
                }
            }
        }
        let io = MlpIo {
            offset: offset as u32,
            x: layout.cols(spec.n_in, 2, 1),
            y: layout.cols(spec.n_out, 1, 1),
            count: Count::Samples,
        };
        // A covers all outputs but the last (whose gradient is then 0) and B adds to output 0.
        let wa = if spec.n_out > 1 { spec.n_out - 1 } else { 1 };
        let grads = GradIo {
            dy_a: DySource { at: layout.cols(wa, 1, 1), out: 0, width: wa },
            dy_b: Some(DySource { at: Cols { col: 1, stride: 2 }, out: 0, width: 1 }),
            dx: layout.cols(n_dx, 1, 0),
            n_dx,
        };
        // A pre-activation within f32 rounding of zero can flip the GPU's ReLU against the
        // reference's (and every gradient behind it): such samples are drawn again.
        let mut x = rows(r, n, io.x.stride);
        let stride = io.x.stride as usize;
        loop {
            let near_kink = near_kink(&spec, &store[offset..][..np], &columns(&x, n, io.x, spec.n_in));
            if near_kink.is_empty() {
                break;
            }
            for s in near_kink {
                x[s * stride..][..stride].copy_from_slice(&rows(r, 1, io.x.stride));
            }
        }
        let dy_a = rows(r, n, grads.dy_a.at.stride);
        let dy_b = rows(r, n, 2);
        Setup { spec, n, io, grads, store, x, dy_a, dy_b }
    }

    fn block(&self) -> &[f64] {
        &self.store[self.io.offset as usize..][..self.spec.n_params() as usize]
    }

    fn x_dense(&self) -> Vec<f64> {
        columns(&self.x, self.n, self.io.x, self.spec.n_in)
    }

    /// The total output gradient the sources describe, dense.
    fn dy(&self) -> Vec<f64> {
        let no = self.spec.n_out as usize;
        let a = self.grads.dy_a;
        let mut dy = vec![0.0; self.n * no];
        for s in 0..self.n {
            for c in 0..a.width as usize {
                dy[s * no + a.out as usize + c] +=
                    self.dy_a[s * a.at.stride as usize + a.at.col as usize + c];
            }
            dy[s * no] += self.dy_b[s * 2 + 1];
        }
        dy
    }

    fn loss(&self, block: &[f64], x: &[f64], dy: &[f64]) -> f64 {
        let (_, y) = reference::forward(&self.spec, block, x);
        y.iter().zip(dy).map(|(y, g)| y * g).sum()
    }
}

/// The GPU's results of one forward, backward and weight-gradient run.
struct Results {
    y: Vec<f32>,
    acts: Vec<f32>,
    dz: Vec<f32>,
    dx: Vec<f32>,
    grad: Vec<f32>,
}

/// The three passes of one setup, built in one style, with their buffers and bind groups
/// (weight gradients sized for `capacity` samples).
struct Passes {
    n: u32,
    batch: wgpu::Buffer,
    y: wgpu::Buffer,
    acts: wgpu::Buffer,
    dz: wgpu::Buffer,
    dx: wgpu::Buffer,
    grad: wgpu::Buffer,
    fwd: FusedForward,
    bwd: FusedBackward,
    wg: FusedWeightGrad,
    fb: wgpu::BindGroup,
    bb: wgpu::BindGroup,
    wb: wgpu::BindGroup,
}

impl Passes {
    fn new(t: &Setup, capacity: u32, style: MlpStyle, write: GradWrite) -> Self {
        let ctx = ctx();
        let spec = &t.spec;
        let n = t.n as u32;
        let batch =
            ctx.storage_init("batch", &[BatchGpu { n_rays: 0, n_samples: n, n_points: 0, first_ray: 0 }]);
        let params = ctx.storage_init("params", &as_f32(&t.store));
        let x = ctx.storage_init("x", &as_f32(&t.x));
        let y = ctx.storage("y", n as u64 * t.io.y.stride as u64 * 4);
        let acts = ctx.storage("acts", n as u64 * spec.acts_width() as u64 * 4);
        let dy_a = ctx.storage_init("dy_a", &as_f32(&t.dy_a));
        let dy_b = ctx.storage_init("dy_b", &as_f32(&t.dy_b));
        let dz = ctx.storage("dz", n as u64 * spec.dz_width() as u64 * 4);
        let dx = ctx.storage("dx", n as u64 * t.grads.dx.stride as u64 * 4);
        // Poisoned where the reduce overwrites; known values where it adds.
        let grad = match write {
            GradWrite::Overwrite => ctx.storage("grad", t.store.len() as u64 * 4),
            GradWrite::Add => ctx.storage_init("grad", &grad_before(t.store.len())),
        };

        let fwd = FusedForward::with_style(ctx, spec, &t.io, true, style).unwrap();
        let bwd = FusedBackward::with_style(ctx, spec, &t.io, &t.grads, style).unwrap();
        let wg = FusedWeightGrad::with_style(ctx, spec, &t.io, capacity, write, style).unwrap();
        let partials = ctx.storage("partials", wg.partials_len() * 4);
        let fb = fwd
            .bind(ctx, &ForwardBuffers { batch: &batch, params: &params, x: &x, y: &y, acts: Some(&acts) });
        let bb = bwd.bind(
            ctx,
            &BackwardBuffers {
                batch: &batch,
                params: &params,
                acts: &acts,
                y: Some(&y),
                dy_a: &dy_a,
                dy_b: Some(&dy_b),
                dz: &dz,
                dx: Some(&dx),
            },
        );
        let wb = wg.bind(
            ctx,
            &WeightGradBuffers {
                batch: &batch,
                x: &x,
                acts: &acts,
                dz: &dz,
                partials: &partials,
                grad: &grad,
            },
        );
        Passes { n, batch, y, acts, dz, dx, grad, fwd, bwd, wg, fb, bb, wb }
    }
}

/// Runs the three passes, direct or indirect (weight gradients sized for `capacity`).
fn run_gpu(t: &Setup, indirect: bool, capacity: u32, style: MlpStyle, write: GradWrite) -> Results {
    let ctx = ctx();
    let p = Passes::new(t, capacity, style, write);
    if indirect {
        let args = DispatchArgs::new(ctx).unwrap();
        let ab = args.bind(ctx, &p.batch);
        run(|pass| {
            args.record(pass, &ab);
            p.fwd.record_indirect(pass, &p.fb, &args);
            p.bwd.record_indirect(pass, &p.bb, &args);
            p.wg.record_batch(pass, &p.wb);
        });
    } else {
        run(|pass| {
            p.fwd.record(pass, &p.fb, p.n);
            p.bwd.record(pass, &p.bb, p.n);
            p.wg.record(pass, &p.wb, p.n);
        });
    }
    let read = |b: &wgpu::Buffer| ctx.read_all::<f32>(b).unwrap();
    Results { y: read(&p.y), acts: read(&p.acts), dz: read(&p.dz), dx: read(&p.dx), grad: read(&p.grad) }
}

/// The magnitudes of the terms behind (acts, y, dz, dx): the reference run on |params|, |x|
/// and |dy| with every ReLU passing (and a sigmoid output's slope at most 1/4), so each
/// bounds the sums whose f32 rounding its value carries.
fn magnitudes(spec: &MlpSpec, block: &[f64], x: &[f64], y: &[f64], dy: &[f64]) -> [Vec<f64>; 4] {
    let linear = MlpSpec { out_activation: OutActivation::None, ..spec.clone() };
    let abs = |v: &[f64]| -> Vec<f64> { v.iter().map(|v| v.abs()).collect() };
    let (acts, z) = reference::forward(&linear, &abs(block), &abs(x));
    let (y_mag, dy_mag): (Vec<f64>, Vec<f64>) = match spec.out_activation {
        OutActivation::None => (z.clone(), abs(dy)),
        OutActivation::Sigmoid => (
            z.iter().map(|z| z / 4.0).collect(),
            dy.iter().zip(y).map(|(g, y)| (g * y * (1.0 - y)).abs()).collect(),
        ),
    };
    let (dz, dx) = reference::backward(&linear, &abs(block), &acts, &z, &dy_mag);
    [acts, y_mag, dz, dx]
}

/// Forward, backward and weight gradients against the reference; the inference forward
/// against the training one.
fn check_against_reference(t: &Setup, got: &Results, style: MlpStyle, layout: Layout) {
    let spec = &t.spec;
    let what = format!("{style:?} {layout:?} {spec:?}");
    let (acts, y) = reference::forward(spec, t.block(), &t.x_dense());
    let (dz, dx) = reference::backward(spec, t.block(), &acts, &y, &t.dy());
    // Values that cancel to near zero are judged against the magnitude of their terms: f32
    // rounding reached 1.1e-6 of it (dz of the seed's MLP) over 20 runs of every spec, and
    // 1e-5 of it passes.
    let [acts_m, y_m, dz_m, dx_m] = magnitudes(spec, t.block(), &t.x_dense(), &y, &t.dy());
    let floor = |m: &[f64]| -> Vec<f64> { m.iter().map(|m| m * 0.1).collect() };
    let got_y = columns_f32(&got.y, t.n, t.io.y, spec.n_out);
    assert_only_columns(&format!("y {what}"), &got.y, t.io.y, spec.n_out);
    for (name, g, want, m) in
        [("y", &got_y, &y, &y_m), ("acts", &got.acts, &acts, &acts_m), ("dz", &got.dz, &dz, &dz_m)]
    {
        assert_close_to_scale(&format!("{name} {what}"), g, want, 1e-4, &floor(m));
    }
    let n_dx = t.grads.n_dx;
    if n_dx > 0 {
        let dense = Cols { col: 0, stride: spec.n_in };
        let (want, m) = (columns(&dx, t.n, dense, n_dx), columns(&dx_m, t.n, dense, n_dx));
        let g = columns_f32(&got.dx, t.n, t.grads.dx, n_dx);
        assert_only_columns(&format!("dx {what}"), &got.dx, t.grads.dx, n_dx);
        assert_close_to_scale(&format!("dx {what}"), &g, &want, 1e-4, &floor(&m));
    }
    let off = t.io.offset as usize;
    let np = spec.n_params() as usize;
    let want = reference::weight_grad(spec, &t.x_dense(), &acts, &dz);
    let g = &got.grad[off..off + np];
    assert_close(&format!("grad {what}"), g, &want, 1e-3, 0.05);
    assert!(norm_rel_err(g, &want) < 1e-5, "grad {what}: {}", norm_rel_err(g, &want));
    assert!(
        got.grad[..off].iter().chain(&got.grad[off + np..]).all(|v| v.is_nan()),
        "grad written outside the block"
    );
}

/// dx and a sample of parameter gradients against finite differences of the reference
/// forward's loss sum(dy · y).
fn check_finite_differences(r: &mut SplitMix64, t: &Setup, got: &Results) {
    let spec = &t.spec;
    let (ni, n_dx) = (spec.n_in as usize, t.grads.n_dx as usize);
    let (x, dy, block) = (t.x_dense(), t.dy(), t.block().to_vec());
    let h = 1e-6;
    // Central differences are exact for the piecewise-linear ReLU layers only where no
    // pre-activation crosses zero within the step: such points are skipped.
    let mask = |b: &[f64], x: &[f64]| -> Vec<bool> {
        reference::forward(spec, b, x).0.iter().map(|a| *a > 0.0).collect()
    };
    let smooth = |x: &[f64], b: &[f64], i: usize, in_x: bool| {
        let at = |d: f64| {
            let (mut xp, mut bp) = (x.to_vec(), b.to_vec());
            if in_x {
                xp[i] += d;
            } else {
                bp[i] += d;
            }
            mask(&bp, &xp)
        };
        let m = mask(b, x);
        at(h) == m && at(-h) == m
    };
    let close = |what: String, fd: f64, g: f64, scale: f64| {
        assert!(
            (fd - g).abs() <= 2e-3 * (fd.abs() + 0.02 * scale),
            "{what}: GPU {g} vs finite difference {fd}"
        );
    };
    if n_dx > 0 {
        let dx_scale = got.dx.iter().map(|v| v.abs() as f64).filter(|v| v.is_finite()).fold(0.0, f64::max);
        let mut checked = 0;
        while checked < 12 {
            let s = (r.next_u64() % t.n as u64) as usize;
            let k = (r.next_u64() % n_dx as u64) as usize;
            // Only sample s depends on its input: difference that sample alone.
            let xs = &x[s * ni..][..ni];
            if !smooth(xs, &block, k, true) {
                continue;
            }
            checked += 1;
            let dys = &dy[s * spec.n_out as usize..][..spec.n_out as usize];
            let fd = wgnerf_tests::finite_diff(xs, k, h, |xp| t.loss(&block, xp, dys));
            let g = got.dx[s * t.grads.dx.stride as usize + t.grads.dx.col as usize + k] as f64;
            close(format!("dx[{s}][{k}] {spec:?}"), fd, g, dx_scale);
        }
    }
    let off = t.io.offset as usize;
    let g = &got.grad[off..off + block.len()];
    let scale = g.iter().map(|v| v.abs() as f64).fold(0.0, f64::max);
    let mut checked = 0;
    while checked < 16 {
        let p = (r.next_u64() % block.len() as u64) as usize;
        if !smooth(&x, &block, p, false) {
            continue;
        }
        checked += 1;
        let fd = wgnerf_tests::finite_diff(&block, p, h, |bp| t.loss(bp, &x, &dy));
        close(format!("param {p} {spec:?}"), fd, g[p] as f64, scale);
    }
}

/// Forward, backward and weight gradients of one spec in every style against the reference
/// and finite differences: 70 samples (a partial last tile), weight gradients sized for 2100
/// (slices past the batch in both styles).
fn check_spec(i: usize) {
    let mut r = rng("fused_mlp");
    let (spec, n_dx) = cases().swap_remove(i);
    for style in styles(&spec) {
        for layout in [Layout::Odd, Layout::Quads] {
            let t = Setup::new(&mut r, spec.clone(), n_dx, 70, layout);
            let got = run_gpu(&t, false, 2100, style, GradWrite::Overwrite);
            check_against_reference(&t, &got, style, layout);
            check_finite_differences(&mut r, &t, &got);
        }
    }
}

/// What the adding reduce finds in the gradient store.
fn grad_before(n: usize) -> Vec<f32> {
    (0..n).map(|i| (i as f32 * 0.37).sin()).collect()
}

/// The adding reduce (a step cut into chunks) adds exactly the overwriting one's sums to the
/// store and leaves the rest of it as it was.
#[test]
fn fused_mlp_weight_grad_adds() {
    let mut r = rng("fused_mlp add");
    let (spec, n_dx) = cases().swap_remove(1);
    for style in styles(&spec) {
        let t = Setup::new(&mut r, spec.clone(), n_dx, 70, Layout::Quads);
        let sums = run_gpu(&t, false, 2100, style, GradWrite::Overwrite).grad;
        let added = run_gpu(&t, false, 2100, style, GradWrite::Add).grad;
        let before = grad_before(added.len());
        let (off, np) = (t.io.offset as usize, spec.n_params() as usize);
        for (i, (&a, &b)) in added.iter().zip(&before).enumerate() {
            let want = if (off..off + np).contains(&i) { b + sums[i] } else { b };
            assert_eq!(a.to_bits(), want.to_bits(), "grad[{i}] {style:?}: {a} vs {want}");
        }
    }
}

#[test]
fn fused_mlp_ngp_density() {
    check_spec(0);
}

#[test]
fn fused_mlp_ngp_colour() {
    check_spec(1);
}

#[test]
fn fused_mlp_seed_density() {
    check_spec(2);
}

#[test]
fn fused_mlp_seed_colour() {
    check_spec(3);
}

#[test]
fn fused_mlp_small_odd() {
    check_spec(4);
}

#[test]
fn fused_mlp_inference_matches_training_forward() {
    let ctx = ctx();
    let mut r = rng("fused_mlp inference");
    let cases = cases().into_iter().flat_map(|(s, _)| styles(&s).into_iter().map(move |st| (s.clone(), st)));
    for ((spec, style), layout) in cases.flat_map(|c| [(c.clone(), Layout::Odd), (c, Layout::Quads)]) {
        let n = 45u32;
        let mut t = Setup::new(&mut r, spec, 0, n as usize, layout);
        t.io.count = Count::Points;
        let batch =
            ctx.storage_init("batch", &[BatchGpu { n_rays: 0, n_samples: 0, n_points: n, first_ray: 0 }]);
        let params = ctx.storage_init("params", &as_f32(&t.store));
        let x = ctx.storage_init("x", &as_f32(&t.x));
        let y = ctx.storage("y", n as u64 * t.io.y.stride as u64 * 4);
        let fwd = FusedForward::with_style(ctx, &t.spec, &t.io, false, style).unwrap();
        let bind =
            fwd.bind(ctx, &ForwardBuffers { batch: &batch, params: &params, x: &x, y: &y, acts: None });
        run(|pass| fwd.record(pass, &bind, n));
        let got = ctx.read_all::<f32>(&y).unwrap();
        let (_, want) = reference::forward(&t.spec, t.block(), &t.x_dense());
        assert_close(
            &format!("y {style:?} {layout:?} {:?}", t.spec),
            &columns_f32(&got, t.n, t.io.y, t.spec.n_out),
            &want,
            1e-4,
            1e-2,
        );
        // Columns outside the outputs stay untouched.
        assert_only_columns(&format!("y {style:?} {layout:?}"), &got, t.io.y, t.spec.n_out);
    }
}

#[test]
fn fused_mlp_indirect_dispatch_matches_reference() {
    let mut r = rng("fused_mlp indirect");
    // 1300 samples in a capacity of 4000: the tiled style fills five slices of sixteen and a
    // bit, the lanes style one of four and a bit.
    for layout in [Layout::Odd, Layout::Quads] {
        let t = Setup::new(&mut r, wgnerf_tests::ngp_mlps().1, 16, 1300, layout);
        for style in styles(&t.spec) {
            let got = run_gpu(&t, true, 4000, style, GradWrite::Overwrite);
            check_against_reference(&t, &got, style, layout);
        }
    }
}

/// Samples per second of each pass of the ngp MLPs at 65,536 samples and of the seed field's
/// at 16,384 (its activations must fit one storage binding), wall clock of submit-and-wait,
/// median of 3: `cargo test --release -p wgnerf-tests --test kernels -- --ignored
/// fused_mlp_rates --nocapture`.
#[test]
#[ignore = "a measurement, not a check"]
fn fused_mlp_rates() {
    let mut r = rng("fused_mlp rates");
    let cases = [
        (wgnerf_tests::ngp_mlps().0, 16, 65_536usize),
        (wgnerf_tests::ngp_mlps().1, 16, 65_536),
        (seed_field().density, 0, 16_384),
        (seed_field().colour, 128, 16_384),
    ];
    for (spec, n_dx, n, style) in
        cases.into_iter().flat_map(|(s, d, n)| styles(&s).into_iter().map(move |st| (s.clone(), d, n, st)))
    {
        let t = Setup::new(&mut r, spec, n_dx, n, Layout::Quads);
        let p = Passes::new(&t, n as u32, style, GradWrite::Overwrite);
        let time = |f: &dyn Fn(&mut wgpu::ComputePass<'_>)| {
            let mut v: Vec<f64> = (0..4)
                .map(|_| {
                    let t0 = std::time::Instant::now();
                    run(f);
                    t0.elapsed().as_secs_f64()
                })
                .skip(1)
                .collect();
            v.sort_by(f64::total_cmp);
            v[1]
        };
        let tf = time(&|pass| p.fwd.record(pass, &p.fb, p.n));
        let tb = time(&|pass| p.bwd.record(pass, &p.bb, p.n));
        let tw = time(&|pass| p.wg.record(pass, &p.wb, p.n));
        let gf = t.spec.forward_flops() as f64 * n as f64 / 1e9;
        println!(
            "{style:?} {:?}: forward {:.0} samples/s ({:.2} GFLOP/s), backward {:.0}/s, weight grads {:.0}/s, all three {:.0}/s",
            t.spec,
            n as f64 / tf,
            gf / tf,
            n as f64 / tb,
            n as f64 / tw,
            n as f64 / (tf + tb + tw)
        );
    }
}

/// The seed field at the seed's defaults.
fn seed_field() -> wgnerf::models::seed::field::SeedField {
    wgnerf::models::seed::field::SeedField::new(&wgnerf::models::seed::network::NetConfig::default()).unwrap()
}
