use wgnerf::cpu;
use wgnerf::kernels::adam::{padded, Adam, AdamGpu, AdamGroup};
use wgnerf_tests::{as_f32, assert_close, ctx, rng, rounded, run, uniform};

/// Three groups with their own learning rate, eps, weight decay and flags (one skipping
/// zero gradients and zeroing the gradient, as the hash grid's), some gradients exactly zero.
#[test]
fn adam_groups_match_reference() {
    let ctx = ctx();
    let mut r = rng("adam");
    // Group bounds and the count off multiples of four: the kernel reads four at a time.
    let n = 3001usize;
    // Parameters start near zero so the result is dominated by the update itself, not by the
    // rounding of p + update.
    let mut p = rounded(&uniform(&mut r, n, -1e-3, 1e-3));
    let mut g = rounded(&uniform(&mut r, n, -0.1, 0.1));
    for gi in g.iter_mut().step_by(7) {
        *gi = 0.0;
    }
    // Whole quads of zeros (the kernel's unit): in the skipping group, in a group that does
    // not skip (its momentum and decay still move them), and across the two groups' border.
    for i in (400..420).chain(1500..1520).chain(996..1008) {
        g[i] = 0.0;
    }
    let mut m = rounded(&uniform(&mut r, n, -0.05, 0.05));
    let mut v: Vec<f64> = rounded(&uniform(&mut r, n, 0.0, 0.01));
    let t = 1 + (r.next_u64() % 2000) as u32;
    let lr = |r: &mut wgnerf::rng::SplitMix64| r.range(1e-4, 1e-2) as f32 as f64;
    let groups = [
        AdamGroup {
            start: 0,
            end: 1001,
            lr: lr(&mut r),
            eps: 1e-15,
            weight_decay: 0.0,
            skip_zero_grad: true,
            zero_grad: true,
        },
        AdamGroup {
            start: 1001,
            end: 2103,
            lr: lr(&mut r),
            eps: 1e-8,
            weight_decay: 1e-2,
            skip_zero_grad: false,
            zero_grad: false,
        },
        AdamGroup {
            start: 2103,
            end: n as u32,
            lr: lr(&mut r),
            eps: 1e-8,
            weight_decay: 0.0,
            skip_zero_grad: false,
            zero_grad: true,
        },
    ];
    let betas = (0.9, 0.99);
    let kernel = Adam::new(ctx, n as u32).unwrap();
    kernel.set(ctx, &AdamGpu::at(t, betas.0, betas.1, &groups)).unwrap();
    // Buffers one value short of the padding are refused.
    let short = ctx.storage("short", n as u64 * 4);
    assert!(kernel.bind(ctx, &short, &short, &short, &short).is_err());
    let (pb, gb, mb, vb) = (
        ctx.storage_init("p", &padded(&as_f32(&p))),
        ctx.storage_init("g", &padded(&as_f32(&g))),
        ctx.storage_init("m", &padded(&as_f32(&m))),
        ctx.storage_init("v", &padded(&as_f32(&v))),
    );
    let bind = kernel.bind(ctx, &pb, &gb, &mb, &vb).unwrap();
    run(|pass| kernel.record(pass, &bind));
    let p0 = p.clone();
    cpu::adam::step(&mut p, &mut g, &mut m, &mut v, t, betas, &groups);
    assert_close("m", &ctx.read::<f32>(&mb, 0, n).unwrap(), &m, 1e-4, 1e-2);
    assert_close("v", &ctx.read::<f32>(&vb, 0, n).unwrap(), &v, 1e-4, 1e-2);
    let all: Vec<f32> = ctx.read_all(&pb).unwrap();
    assert!(all[n..].iter().all(|&x| x == 0.0), "the padding past the groups is left alone");
    let got = &all[..n];
    let step = |a: &[f32]| a.iter().zip(&p0).map(|(&x, &y)| x as f64 - y).collect::<Vec<_>>();
    let want: Vec<f64> = p.iter().zip(&p0).map(|(x, y)| x - y).collect();
    let got_step = step(got);
    assert_close("update", &as_f32(&got_step), &want, 1e-3, 1e-2);
    // Skipped parameters are bit-for-bit untouched; zeroed gradients are zero.
    for i in (0..1000).step_by(7).chain(400..420).chain(996..1001) {
        assert_eq!(got[i], p0[i] as f32, "param {i} has a zero gradient in a skipping group");
    }
    for i in (1001..1008).chain(1500..1520) {
        assert_ne!(got[i], p0[i] as f32, "param {i} has a zero gradient in a group that does not skip");
    }
    assert_eq!(
        ctx.read::<f32>(&gb, 0, n).unwrap(),
        as_f32(&g),
        "gradients zeroed where asked, kept elsewhere"
    );
    // A group past the parameters is refused.
    let too_far = [AdamGroup { end: n as u32 + 1, ..groups[0] }];
    assert!(kernel.set(ctx, &AdamGpu::at(t, 0.9, 0.99, &too_far)).is_err());
}
