//! Streaming inference of the learned mappers: the burn-free frozen forward equals burn's, pushes
//! allocate nothing once running (a counting allocator, this thread only), and the dense
//! supervision forward is causal.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use burn::tensor::Tensor;
use calm::mapper::nets::Arch;
use calm::mapper::train::init_net;
use calm::mapper::{Normalization, StreamingMapper, StreamingNet, WindowShape, X_DIM};

struct Counting;

thread_local! {
    static COUNT: Cell<Option<usize>> = const { Cell::new(None) };
}

// SAFETY: forwards to the system allocator; the counter is a const-initialised thread local.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let _ = COUNT.try_with(|c| c.set(c.get().map(|n| n + 1)));
        // SAFETY: the caller's layout is passed on unchanged.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: `p` was allocated by `System` with `l` (every allocation goes through it).
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        let _ = COUNT.try_with(|c| c.set(c.get().map(|n| n + 1)));
        // SAFETY: as for `dealloc`; the new size is the caller's.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// Allocations this thread makes inside `f`.
fn allocations<R>(f: impl FnOnce() -> R) -> (usize, R) {
    COUNT.with(|c| c.set(Some(0)));
    let r = f();
    let n = COUNT.with(|c| c.replace(None)).unwrap_or(0);
    (n, r)
}

const H: usize = 20;
const F: usize = 5;

fn archs() -> Vec<Arch> {
    vec![
        Arch::Mlp {
            hidden: vec![32, 17],
        },
        Arch::Gru {
            hidden: 12,
            layers: 2,
            encoder: vec![],
            head: vec![],
            skip_input: false,
        },
        // A per-step encoder and an MLP head around the GRU.
        Arch::Gru {
            hidden: 12,
            layers: 2,
            encoder: vec![10, 14],
            head: vec![9],
            skip_input: false,
        },
        // The head reading the latest row beside the state: raw, then encoded.
        Arch::Gru {
            hidden: 12,
            layers: 1,
            encoder: vec![],
            head: vec![],
            skip_input: true,
        },
        Arch::Gru {
            hidden: 12,
            layers: 2,
            encoder: vec![10],
            head: vec![9],
            skip_input: true,
        },
        Arch::Transformer {
            d_model: 16,
            layers: 1,
            heads: 4,
            d_ff: 24,
            dropout: 0.0,
            pos_init_std: 1.0,
            patch: 1,
        },
        Arch::Transformer {
            d_model: 16,
            layers: 3,
            heads: 2,
            d_ff: 20,
            dropout: 0.0,
            pos_init_std: 1.0,
            patch: 1,
        },
        // Tokens of 4 rows: 5 tokens for the 20-row window.
        Arch::Transformer {
            d_model: 16,
            layers: 2,
            heads: 2,
            d_ff: 20,
            dropout: 0.0,
            pos_init_std: 1.0,
            patch: 4,
        },
    ]
}

fn sample(k: usize) -> [f64; X_DIM] {
    std::array::from_fn(|c| ((k * 7 + c * 3) as f64 * 0.05).sin() * (1.0 + c as f64 * 0.1))
}

fn norm() -> Normalization {
    Normalization {
        velocity_scale: Some(0.5),
        relative_positions: true,
        anchor_lag: 3,
        dilation: Default::default(),
        hysteresis_widths: vec![],
        load_channel_velocity: None,
        x_mean: vec![0.1; X_DIM],
        x_std: vec![1.3; X_DIM],
        y_mean: vec![0.2; 6],
        y_std: vec![0.7; 6],
    }
}

/// [`norm`] with hysteresis channels of two widths and load channels (48 values a row).
fn norm_hysteresis() -> Normalization {
    let w = X_DIM + 18;
    Normalization {
        hysteresis_widths: vec![0.02, 0.3],
        load_channel_velocity: Some(0.05),
        x_mean: (0..w).map(|c| 0.1 - 0.002 * c as f64).collect(),
        x_std: (0..w).map(|c| 1.3 + 0.01 * c as f64).collect(),
        ..norm()
    }
}

/// Both encodings, each with its window shape.
fn norms() -> [(Normalization, WindowShape); 2] {
    [norm(), norm_hysteresis()].map(|n| {
        let width = n.row_width();
        (n, WindowShape { rows: H, width })
    })
}

#[test]
fn frozen_forward_equals_burn_for_every_learned_mapper() {
    let dev = calm::nn::cpu();
    for (n, shape) in norms() {
        for (i, arch) in archs().iter().enumerate() {
            let net = init_net(arch, shape, F, 11 + i as u64, &dev).with_skip(
                [0.5, -0.3, 0.2, 1.0, 0.0, 0.7],
                [0.1, 0.0, -0.2, 0.3, 0.05, -0.1],
            );
            let rows: Vec<[f64; X_DIM]> = (0..H).map(sample).collect();
            let mut window = Vec::new();
            n.encode_window(&rows, &mut window);
            assert_eq!(window.len(), H * shape.width);
            let want = calm::nn::to_vec(net.forward(calm::nn::tensor3(
                window.clone(),
                [1, H, shape.width],
                &dev,
            )));
            let mut frozen = net.freeze(H);
            assert_eq!(frozen.width(), shape.width);
            let got = frozen.forward_first(&window);
            for j in 0..6 {
                assert!(
                    (got[j] - want[j]).abs() < 1e-4 * (1.0 + want[j].abs()),
                    "{} ({} a row) joint {j}: frozen {} vs burn {}",
                    arch.name(),
                    shape.width,
                    got[j],
                    want[j]
                );
            }
        }
    }
}

#[test]
fn streaming_pushes_allocate_nothing_once_running() {
    let dev = calm::nn::cpu();
    for ((n, shape), arch) in norms()
        .into_iter()
        .flat_map(|ns| archs().into_iter().map(move |a| (ns.clone(), a)))
    {
        let mut s = StreamingNet::new(init_net(&arch, shape, F, 3, &dev), n, H, 4);
        for k in 0..H + 8 {
            s.push(&sample(k));
        }
        let (n, outs) = allocations(|| {
            let mut outs = 0;
            for k in 0..64 {
                if let Some(c) = s.push(&sample(H + 8 + k)) {
                    assert!(c.iter().all(|v| v.is_finite()));
                    outs += 1;
                }
            }
            outs
        });
        assert_eq!(outs, 16, "every 4th push answers");
        // The counter sees allocations: burn's forward of the same network makes some.
        let net = init_net(&arch, shape, F, 3, &dev);
        let x = calm::nn::tensor3(vec![0.1; H * shape.width], [1, H, shape.width], &dev);
        let (n_burn, _) = allocations(|| calm::nn::to_vec(net.forward(x)));
        assert!(n_burn > 0, "the counting allocator counts nothing");
        assert_eq!(
            n,
            0,
            "{} ({} a row): {n} allocations in 64 streaming pushes",
            arch.name(),
            shape.width
        );
    }
}

#[test]
fn dense_forward_is_causal_and_ends_in_the_plain_forward() {
    let dev = calm::nn::cpu();
    let k = 6;
    // The MLP and a patched Transformer forecast from the final token only.
    let dense = |a: &Arch| !matches!(a, Arch::Mlp { .. } | Arch::Transformer { patch: 2.., .. });
    for arch in archs().into_iter().filter(dense) {
        let shape = WindowShape {
            rows: H,
            width: X_DIM,
        };
        let net = init_net(&arch, shape, F, 5, &dev);
        let rows: Vec<[f64; X_DIM]> = (0..H).map(sample).collect();
        let mut a = Vec::new();
        norm().encode_window(&rows, &mut a);
        let mut b = a.clone();
        for v in &mut b[(H - 1) * X_DIM..] {
            *v += 0.5; // change only the final input row
        }
        let fa = |w: &Vec<f32>| {
            calm::nn::to_vec(net.forward_tail(calm::nn::tensor3(w.clone(), [1, H, X_DIM], &dev), k))
        };
        let (ta, tb) = (fa(&a), fa(&b));
        let per = F * 6;
        assert_eq!(ta.len(), k * per);
        // Tokens before the last see none of the change; the last does.
        let diff = |r: usize| {
            (0..per)
                .map(|i| (ta[r * per + i] - tb[r * per + i]).abs())
                .fold(0.0, f32::max)
        };
        for r in 0..k - 1 {
            assert!(
                diff(r) < 1e-6,
                "{}: token {} changed by {} with a later input",
                arch.name(),
                H - k + r,
                diff(r)
            );
        }
        assert!(
            diff(k - 1) > 1e-4,
            "{}: the final token ignores its own input",
            arch.name()
        );
        let plain: Vec<f32> = calm::nn::to_vec(net.forward(Tensor::from_data(
            burn::tensor::TensorData::new(a.clone(), [1, H, X_DIM]),
            &dev,
        )));
        let last = &ta[(k - 1) * per..];
        assert!(
            plain.iter().zip(last).all(|(x, y)| (x - y).abs() < 1e-5),
            "{}: forward_tail's last row is forward",
            arch.name()
        );
    }
}

#[test]
fn anchor_lag_takes_positions_relative_to_an_earlier_row() {
    let rows: Vec<[f64; X_DIM]> = (0..H).map(sample).collect();
    let n = Normalization {
        velocity_scale: None,
        relative_positions: true,
        anchor_lag: 4,
        dilation: Default::default(),
        hysteresis_widths: vec![],
        load_channel_velocity: None,
        x_mean: vec![0.0; X_DIM],
        x_std: vec![1.0; X_DIM],
        y_mean: vec![0.0; 6],
        y_std: vec![1.0; 6],
    };
    let mut out = Vec::new();
    n.encode_window(&rows, &mut out);
    let anchor = &rows[H - 1 - 4];
    for (r, row) in rows.iter().enumerate() {
        for j in 0..6 {
            // q^cmd and q^sim relative to the anchor's q^sim; velocities and τ untouched.
            assert!((out[r * X_DIM + j] as f64 - (row[j] - anchor[12 + j])).abs() < 1e-5);
            assert!((out[r * X_DIM + 12 + j] as f64 - (row[12 + j] - anchor[12 + j])).abs() < 1e-5);
            assert!((out[r * X_DIM + 24 + j] as f64 - row[24 + j]).abs() < 1e-5);
        }
    }
    // The anchor row's own q^sim is zero.
    assert!((0..6).all(|j| out[(H - 5) * X_DIM + 12 + j].abs() < 1e-6));
}

/// The frozen student (deploy path) gives burn's actions and stage logits on the same history,
/// and allocates nothing per step.
#[test]
fn the_frozen_student_matches_burn_and_allocates_nothing_per_step() {
    use calm::demos::CurrentMode;
    use calm::student::{act_on, StudentArch, StudentSpec, STUDENT_FORMAT};
    use calm::task::{ObsHistory, HISTORY_K, OBS_D};
    let dev = calm::nn::cpu();
    for (layers, hidden) in [(1, 16), (2, 40)] {
        let arch = StudentArch {
            encoder: 24,
            hidden,
            layers,
            action_head: vec![20, 17],
            stage_head: vec![12],
        };
        let net = arch.init(&dev);
        let spec = StudentSpec {
            format: STUDENT_FORMAT.into(),
            arch,
            stage_head: true,
            history: HISTORY_K,
            obs_dim: OBS_D,
            current: CurrentMode::Measured,
            mapper: None,
            obs_mean: (0..OBS_D).map(|c| 0.1 * c as f64).collect(),
            obs_std: (0..OBS_D).map(|c| 0.5 + 0.05 * c as f64).collect(),
            demos: "test".into(),
        };
        let mut frozen = net.to_frozen(&spec);
        let mut hist = ObsHistory::new();
        let row = |k: usize| -> [f32; OBS_D] {
            std::array::from_fn(|c| ((k * 7 + c * 3) as f32 * 0.37).sin() * (1.0 + c as f32 * 0.1))
        };
        for k in 0..HISTORY_K + 5 {
            hist.push(row(k));
        }
        let want = act_on(&net, &spec, std::slice::from_ref(&hist));
        let got = frozen.step(&hist);
        for j in 0..6 {
            assert!(
                (got.action[j] - want.0[0][j]).abs() < 1e-4,
                "{got:?} vs {want:?}"
            );
        }
        for j in 0..3 {
            assert!(
                (got.stage_logits[j] - want.1[j]).abs() < 1e-4,
                "{got:?} vs {want:?}"
            );
        }
        let (n, _) = allocations(|| {
            for k in 0..16 {
                hist.push(row(100 + k));
                let s = frozen.step(&hist);
                assert!(s.action.iter().all(|v| v.is_finite() && v.abs() < 1.0));
            }
        });
        assert_eq!(n, 0, "{n} allocations in 16 frozen student steps");
        // The kept first-layer projections give what a fresh student computes from the whole
        // window: on steps that move the history on by one row, after an episode reset, and
        // when a row repeats.
        for k in 0..40 {
            match k {
                10 | 25 => hist.reset(),
                _ => {}
            }
            hist.push(if k % 7 == 3 { row(200) } else { row(300 + k) });
            let got = frozen.step(&hist);
            let want = net.to_frozen(&spec).step(&hist);
            for j in 0..6 {
                assert!(
                    (got.action[j] - want.action[j]).abs() < 1e-6,
                    "step {k}: {got:?} vs {want:?}"
                );
            }
            for j in 0..3 {
                assert!(
                    (got.stage_logits[j] - want.stage_logits[j]).abs() < 1e-5,
                    "step {k}: {got:?} vs {want:?}"
                );
            }
        }
    }
}
