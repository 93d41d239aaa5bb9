use wgnerf::kernels::matmul::Matmul;
use wgnerf_tests::{as_f32, assert_close, ctx, rng, rounded, run, uniform};

#[test]
fn matmul_matches_reference() {
    let ctx = ctx();
    let mut r = rng("matmul");
    for (n, k, m) in [(100usize, 33usize, 128usize), (64, 200, 64), (37, 7, 3)] {
        let x = rounded(&uniform(&mut r, n * k, -1.0, 1.0));
        let w = rounded(&uniform(&mut r, k * m, -1.0, 1.0));
        let kernel = Matmul::new(ctx, n as u32, k as u32, m as u32).unwrap();
        let (xb, wb) = (ctx.storage_init("x", &as_f32(&x)), ctx.storage_init("w", &as_f32(&w)));
        let y = ctx.storage("y", (n * m * 4) as u64);
        let bind = kernel.bind(ctx, &xb, &wb, &y);
        run(|pass| kernel.record(pass, &bind));
        let want = wgnerf::cpu::matmul::matmul(&x, &w, n, k, m);
        assert_close(&format!("y {n}x{k}x{m}"), &ctx.read_all::<f32>(&y).unwrap(), &want, 1e-4, 0.1);
    }
}
