//! Data-parallel gradients on the CPU cores: flex runs most element-wise work on one thread and
//! a Transformer-mapper step used 1.06 of 2 cores (perf stat). Splitting a batch into equal
//! parts, running forward and backward of each part on its own rayon task and averaging the
//! gradients gives the gradient of the whole batch's mean loss with both cores busy.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor};

/// How many equal parts a batch is split into for data-parallel gradients: one per core, as long
/// as the batch divides evenly (the result does not depend on it beyond float rounding).
pub fn parallel_parts(batch: usize) -> usize {
    let cores = rayon::current_num_threads().max(1);
    (1..=cores)
        .rev()
        .find(|p| batch.is_multiple_of(*p) && batch / p >= 8)
        .unwrap_or(1)
}

/// Gradients of the mean of `loss(model, i)` over the `parts` parts, and the mean loss value.
/// Each `loss(m, i)` must be the mean loss of `m` over an equally sized part of the batch.
pub fn mean_grads<M, F>(model: &M, device: &Device, parts: usize, loss: F) -> (GradientsParams, f64)
where
    M: Module + Sync,
    F: Fn(&M, usize) -> Tensor<1> + Sync,
{
    let parts = parts.max(1);
    let run = |i: usize| {
        // Each part on its own fork of the parameters (same ids, new leaves): burn keeps one
        // locked autodiff graph per set of connected nodes, so parts sharing leaves would run
        // their backward passes one after the other.
        let m = if parts == 1 {
            model.clone()
        } else {
            model.clone().fork(device)
        };
        let l = loss(&m, i);
        let v = super::to_vec(l.clone().detach())
            .first()
            .copied()
            .unwrap_or(f32::NAN) as f64;
        (GradientsParams::from_grads(l.backward(), &m), v)
    };
    // Plain scoped threads, not rayon tasks: burn's autodiff takes locks, and a rayon worker
    // that holds one while waiting inside a parallel kernel may steal the other part's task and
    // block on the same lock (seen: a deadlock at 0 % CPU).
    let results: Vec<(GradientsParams, f64)> = if parts == 1 {
        vec![run(0)]
    } else {
        std::thread::scope(|s| {
            let handles: Vec<_> = (0..parts).map(|i| s.spawn(move || run(i))).collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("gradient worker panicked"))
                .collect()
        })
    };
    let mean_loss = results.iter().map(|r| r.1).sum::<f64>() / parts as f64;
    let mut grads: Vec<GradientsParams> = results.into_iter().map(|r| r.0).collect();
    if grads.len() == 1 {
        return (grads.pop().unwrap_or_default(), mean_loss);
    }
    struct Merge<'a> {
        parts: &'a mut [GradientsParams],
        out: GradientsParams,
    }
    impl ModuleVisitor for Merge<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let n = self.parts.len() as f32;
            let mut sum: Option<Tensor<D>> = None;
            for g in self.parts.iter_mut() {
                if let Some(t) = g.remove::<D>(param.id) {
                    sum = Some(match sum {
                        Some(s) => s + t,
                        None => t,
                    });
                }
            }
            if let Some(s) = sum {
                self.out.register::<D>(param.id, s.div_scalar(n));
            }
        }
    }
    let mut m = Merge {
        parts: &mut grads,
        out: GradientsParams::new(),
    };
    model.visit(&mut m);
    (m.out, mean_loss)
}
