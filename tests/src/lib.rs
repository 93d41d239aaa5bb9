//! Helpers shared by the integration tests: one GPU context per test binary (poisoning every
//! buffer it creates), random inputs, and comparisons that never let NaN pass.

use std::sync::OnceLock;

use wgnerf::gpu::GpuContext;
use wgnerf::rng::SplitMix64;

/// The test device. Without an adapter the tests fail (they never skip): CI must have one.
pub fn ctx() -> &'static GpuContext {
    static CTX: OnceLock<GpuContext> = OnceLock::new();
    CTX.get_or_init(|| {
        let ctx = open();
        eprintln!("adapter: {}", ctx.adapter);
        ctx
    })
}

/// A fresh GPU context of its own (poisoning every buffer it creates), for tests that need one
/// per learner.
pub fn context() -> std::sync::Arc<GpuContext> {
    std::sync::Arc::new(open())
}

/// A device poisoning every buffer it creates, through the back end `WGNERF_TEST_BACKEND`
/// names (`gl` for the GL job), else the default ones.
fn open() -> GpuContext {
    let backend = std::env::var("WGNERF_TEST_BACKEND")
        .ok()
        .map(|b| b.parse().unwrap_or_else(|e| panic!("WGNERF_TEST_BACKEND: {e}")));
    let mut ctx =
        GpuContext::open(None, backend).unwrap_or_else(|e| panic!("GPU tests need an adapter: {e}"));
    ctx.poison_new_buffers = true;
    ctx
}

/// `n` cameras around the origin with f32-exact poses, and random RGBA images of `w`×`h`.
pub fn views(r: &mut SplitMix64, n: usize, w: u32, h: u32) -> (Vec<wgnerf::camera::Camera>, Vec<Vec<u8>>) {
    use glam::DVec3;
    let cams = (0..n)
        .map(|i| {
            let a = i as f64 / n as f64 * std::f64::consts::TAU;
            let eye = DVec3::new(a.cos() * 4.0, a.sin() * 4.0, 1.0 + r.range(-0.5, 0.5));
            let mut c = wgnerf::camera::Camera::look_at(eye, DVec3::ZERO, DVec3::Z, 1.2 * w as f64, w, h);
            c.c2w = c.c2w.as_mat4().as_dmat4();
            c
        })
        .collect();
    let imgs = (0..n).map(|_| (0..w * h * 4).map(|_| (r.next_u64() % 256) as u8).collect()).collect();
    (cams, imgs)
}

/// A generator seeded from the clock (printed, so a failure can be replayed with
/// `WGNERF_TEST_SEED`), so every run draws fresh inputs.
pub fn rng(test: &str) -> SplitMix64 {
    let seed = std::env::var("WGNERF_TEST_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or_else(|| {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(1)
    });
    eprintln!("{test}: WGNERF_TEST_SEED={seed}");
    SplitMix64::new(seed)
}

pub fn uniform(rng: &mut SplitMix64, n: usize, lo: f64, hi: f64) -> Vec<f64> {
    (0..n).map(|_| rng.range(lo, hi)).collect()
}

/// f64 values as the f32 the GPU gets, and back: the CPU reference then sees exactly the
/// GPU's inputs.
pub fn as_f32(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

pub fn rounded(v: &[f64]) -> Vec<f64> {
    v.iter().map(|&x| x as f32 as f64).collect()
}

/// Elementwise relative comparison: |gpu - cpu| <= tol * (|cpu| + floor), where `floor` is
/// the RMS of the reference times `floor_frac` (so values that cancel to near zero are
/// judged against the tensor's scale). NaN or infinity on the GPU side always fails.
pub fn assert_close(what: &str, gpu: &[f32], cpu: &[f64], tol: f64, floor_frac: f64) {
    let rms = (cpu.iter().map(|x| x * x).sum::<f64>() / cpu.len() as f64).sqrt();
    assert_close_to_scale(what, gpu, cpu, tol, &vec![rms * floor_frac; cpu.len()]);
}

/// As [`assert_close`], but element `i` is judged against `|cpu[i]| + floor[i]`: for sums
/// whose terms partly cancel, `floor` is the magnitude of the terms times the fraction of it
/// f32 rounding may reach.
pub fn assert_close_to_scale(what: &str, gpu: &[f32], cpu: &[f64], tol: f64, floor: &[f64]) {
    assert_eq!(gpu.len(), cpu.len(), "{what}: length differs");
    assert_eq!(floor.len(), cpu.len(), "{what}: floor length differs");
    assert!(!cpu.is_empty(), "{what}: nothing to compare");
    let rms = (cpu.iter().map(|x| x * x).sum::<f64>() / cpu.len() as f64).sqrt();
    let mut worst = (0usize, 0.0f64);
    for (i, ((&g, &c), &floor)) in gpu.iter().zip(cpu).zip(floor).enumerate() {
        let floor = floor + 1e-30;
        assert!(g.is_finite(), "{what}[{i}]: GPU wrote {g} (unwritten or overflowed), reference {c}");
        assert!(c.is_finite(), "{what}[{i}]: reference is {c}");
        assert!(floor.is_finite() && floor > 0.0, "{what}[{i}]: floor is {floor}");
        let err = (g as f64 - c).abs() / (c.abs() + floor);
        if err > worst.1 {
            worst = (i, err);
        }
    }
    let (i, err) = worst;
    assert!(
        err <= tol,
        "{what}: relative error {err:.3e} > {tol:e} at [{i}]: GPU {} vs reference {} (rms {rms:.3e})",
        gpu[i],
        cpu[i]
    );
}

/// ||gpu - cpu|| / ||cpu||, for sums over many terms where single elements may cancel.
pub fn norm_rel_err(gpu: &[f32], cpu: &[f64]) -> f64 {
    assert_eq!(gpu.len(), cpu.len());
    assert!(gpu.iter().all(|g| g.is_finite()), "GPU result holds NaN or infinity");
    let num: f64 = gpu.iter().zip(cpu).map(|(&g, &c)| (g as f64 - c).powi(2)).sum();
    let den: f64 = cpu.iter().map(|c| c * c).sum();
    (num / den.max(1e-300)).sqrt()
}

/// Records `f` in one compute pass, submits and waits.
pub fn run(f: impl FnOnce(&mut wgpu::ComputePass<'_>)) {
    let ctx = ctx();
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    {
        let mut pass = encoder.begin_compute_pass(&Default::default());
        f(&mut pass);
    }
    ctx.queue.submit([encoder.finish()]);
    ctx.wait().expect("GPU error");
}

/// Central finite difference of `f` at `x` along coordinate `i`.
pub fn finite_diff(x: &[f64], i: usize, h: f64, f: impl Fn(&[f64]) -> f64) -> f64 {
    let mut xp = x.to_vec();
    let mut xm = x.to_vec();
    xp[i] += h;
    xm[i] -= h;
    (f(&xp) - f(&xm)) / (2.0 * h)
}

/// A scratch folder `name` under cargo's `target/tmp` (not the system's temporary folder, so test
/// runs leave nothing behind there), emptied first.
#[macro_export]
macro_rules! scratch {
    ($name:expr) => {
        $crate::scratch_in(env!("CARGO_TARGET_TMPDIR"), $name)
    };
}

/// What `scratch!` expands to: `base/name`, emptied first; under the system's temporary folder
/// where `base` cannot be written (a test executable carried to another machine).
pub fn scratch_in(base: &str, name: &str) -> std::path::PathBuf {
    let fresh = |dir: std::path::PathBuf| {
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).is_ok().then_some(dir)
    };
    fresh(std::path::Path::new(base).join(name))
        .or_else(|| fresh(std::env::temp_dir().join(format!("wgnerf-test-{name}"))))
        .expect("a scratch folder")
}

/// `base` with fields assigned, for the library's `#[non_exhaustive]` configurations that a
/// struct expression cannot build outside it: `with!(NetConfig::default(), hidden = 16)`.
#[macro_export]
macro_rules! with {
    ($base:expr, $($field:ident = $value:expr),+ $(,)?) => {{
        let mut v = $base;
        $(v.$field = $value;)+
        v
    }};
}

/// The ngp model's density and colour MLPs as it builds them at its default configuration.
pub fn ngp_mlps() -> (wgnerf::kernels::fused_mlp::spec::MlpSpec, wgnerf::kernels::fused_mlp::spec::MlpSpec) {
    let field = wgnerf::models::ngp::field::FieldLayout::new(&wgnerf::NgpConfig::default())
        .expect("the default ngp configuration");
    (field.density, field.colour)
}
