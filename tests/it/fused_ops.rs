//! The fused flex ops equal burn's composite ops in value and gradient (regression: a wrong
//! backward would train silently worse, not fail).

use burn::tensor::{Distribution, Tensor};
use calm::nn::{causal_softmax, cpu, cpu_autodiff, elu, gelu, sigmoid, tanh, to_vec};

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

fn reference_causal_softmax(x: Tensor<4>) -> Tensor<4> {
    let t = x.dims()[3];
    let mut m = vec![0.0f32; t * t];
    for i in 0..t {
        for j in i + 1..t {
            m[i * t + j] = -1.0e9;
        }
    }
    let bias: Tensor<4> = calm::nn::tensor2(m, [t, t], &x.device()).reshape([1, 1, t, t]);
    burn::tensor::activation::softmax(x + bias, 3)
}

#[test]
fn causal_softmax_matches_masked_softmax_in_value_and_gradient() {
    let dev = cpu_autodiff();
    dev.seed(1);
    let x: Tensor<4> =
        Tensor::random([3, 2, 17, 17], Distribution::Normal(0.0, 2.0), &dev).require_grad();
    let w: Tensor<4> = Tensor::random([3, 2, 17, 17], Distribution::Normal(0.0, 1.0), &dev);
    let a = causal_softmax(x.clone());
    let b = reference_causal_softmax(x.clone());
    assert!(max_diff(&to_vec(a.clone()), &to_vec(b.clone())) < 1e-6);
    // Masked entries are exactly zero; rows sum to one.
    let v = to_vec(a.clone());
    assert_eq!(v[1], 0.0);
    assert!((v[..17].iter().sum::<f32>() - 1.0).abs() < 1e-6);
    let ga = x.grad(&(a * w.clone()).sum().backward()).unwrap();
    let gb = x.grad(&(b * w).sum().backward()).unwrap();
    assert!(max_diff(&to_vec(ga), &to_vec(gb)) < 1e-5);
}

/// The last Q query rows of a square causal softmax are the rectangular `[.., Q, T]` one
/// (regression: the mask offset of the dense-supervision last layer).
#[test]
fn rectangular_causal_softmax_equals_the_last_rows_of_the_square_one() {
    let dev = cpu_autodiff();
    dev.seed(3);
    let (q, t) = (5, 13);
    let x: Tensor<4> = Tensor::random([2, 3, t, t], Distribution::Normal(0.0, 2.0), &dev);
    let w: Tensor<4> = Tensor::random([2, 3, q, t], Distribution::Normal(0.0, 1.0), &dev);
    let tail = x.clone().narrow(2, t - q, q).detach().require_grad();
    let a = causal_softmax(tail.clone());
    let b = reference_causal_softmax(x.detach().require_grad()).narrow(2, t - q, q);
    assert!(max_diff(&to_vec(a.clone()), &to_vec(b)) < 1e-6);
    // Row 0 is token t − q: it sees columns 0..=t − q and nothing after.
    let v = to_vec(a.clone());
    assert!(v[t - q] > 0.0 && v[t - q + 1..t].iter().all(|p| *p == 0.0));
    // Gradient against burn's masked softmax on the same rectangular input.
    let mut m = vec![0.0f32; q * t];
    for i in 0..q {
        for j in t - q + i + 1..t {
            m[i * t + j] = -1.0e9;
        }
    }
    let bias: Tensor<4> = calm::nn::tensor2(m, [q, t], &dev).reshape([1, 1, q, t]);
    let r = burn::tensor::activation::softmax(tail.clone() + bias, 3);
    let ga = tail.grad(&(a * w.clone()).sum().backward()).unwrap();
    let gr = tail.grad(&(r * w).sum().backward()).unwrap();
    assert!(max_diff(&to_vec(ga), &to_vec(gr)) < 1e-5);
    // One query (the streaming case) is a plain softmax over every key.
    let one = causal_softmax(tail.clone().narrow(2, q - 1, 1));
    let plain = burn::tensor::activation::softmax(tail.narrow(2, q - 1, 1), 3);
    assert!(max_diff(&to_vec(one), &to_vec(plain)) < 1e-6);
}

#[test]
fn fused_gelu_matches_the_tanh_form_and_its_gradient() {
    let dev = cpu_autodiff();
    dev.seed(2);
    let x: Tensor<2> =
        Tensor::random([64, 33], Distribution::Normal(0.0, 3.0), &dev).require_grad();
    let w: Tensor<2> = Tensor::random([64, 33], Distribution::Normal(0.0, 1.0), &dev);
    // Composite reference: 0.5·x·(1 + tanh(√(2/π)(x + 0.044715x³))).
    let k = (2.0f32 / std::f32::consts::PI).sqrt();
    let r = x.clone().mul_scalar(0.5)
        * (x.clone() + x.clone().powi_scalar(3).mul_scalar(0.044715))
            .mul_scalar(k)
            .tanh()
            .add_scalar(1.0);
    let a = gelu(x.clone());
    assert!(max_diff(&to_vec(a.clone()), &to_vec(r.clone())) < 1e-5);
    let ga = x.grad(&(a * w.clone()).sum().backward()).unwrap();
    let gr = x.grad(&(r * w).sum().backward()).unwrap();
    assert!(max_diff(&to_vec(ga), &to_vec(gr)) < 1e-4);
    // Within 1e-3 of the erf form.
    let e = burn::tensor::activation::gelu(x.clone());
    assert!(max_diff(&to_vec(gelu(x)), &to_vec(e)) < 1e-3);
}

#[test]
fn fused_ops_run_on_plain_tensors_and_non_contiguous_input() {
    let dev = cpu();
    let x: Tensor<4> = Tensor::random([2, 3, 9, 9], Distribution::Normal(0.0, 1.0), &dev);
    let xt = x.clone().swap_dims(2, 3); // strided view
    let a = causal_softmax(xt.clone());
    let b = reference_causal_softmax(xt);
    assert!(max_diff(&to_vec(a), &to_vec(b)) < 1e-6);
    let g = gelu(x.clone().swap_dims(1, 2));
    let r = calm::nn::gelu(x.swap_dims(1, 2));
    assert!(max_diff(&to_vec(g.clone()), &to_vec(r)) < 1e-6);
    assert!(to_vec(g).iter().all(|v| v.is_finite()));
}

#[test]
fn data_parallel_gradients_equal_the_whole_batch_gradient() {
    use burn::module::Module;
    use burn::nn::{Linear, LinearConfig};
    let dev = cpu_autodiff();
    dev.seed(5);
    let lin: Linear = LinearConfig::new(7, 3).init(&dev);
    let x: Tensor<2> = Tensor::random([16, 7], Distribution::Normal(0.0, 1.0), &dev);
    let loss = |m: &Linear, rows: std::ops::Range<usize>| {
        gelu(m.forward(x.clone().narrow(0, rows.start, rows.len())))
            .powi_scalar(2)
            .mean()
    };
    let (g1, l1) = calm::nn::mean_grads(&lin, &dev, 1, |m, _| loss(m, 0..16));
    let (g2, l2) = calm::nn::mean_grads(&lin, &dev, 2, |m, i| loss(m, i * 8..(i + 1) * 8));
    assert!((l1 - l2).abs() < 1e-6, "{l1} vs {l2}");
    let mut ids = Vec::new();
    struct Ids<'a>(&'a mut Vec<burn::module::ParamId>);
    impl burn::module::ModuleVisitor for Ids<'_> {
        fn visit_float<const D: usize>(&mut self, p: &burn::module::Param<Tensor<D>>) {
            self.0.push(p.id);
        }
    }
    lin.visit(&mut Ids(&mut ids));
    assert_eq!(ids.len(), 2);
    let w1 = to_vec(g1.get::<2>(ids[0]).unwrap());
    let w2 = to_vec(g2.get::<2>(ids[0]).unwrap());
    assert!(max_diff(&w1, &w2) < 1e-6, "weight gradients differ");
    let b1 = to_vec(g1.get::<1>(ids[1]).unwrap());
    let b2 = to_vec(g2.get::<1>(ids[1]).unwrap());
    assert!(max_diff(&b1, &b2) < 1e-6, "bias gradients differ");
    assert!(w1.iter().any(|v| v.abs() > 1e-4));
}

#[test]
fn fused_elu_matches_burn_elu_in_value_and_gradient() {
    let dev = cpu_autodiff();
    dev.seed(8);
    let x: Tensor<2> =
        Tensor::random([40, 17], Distribution::Normal(0.0, 2.0), &dev).require_grad();
    let w: Tensor<2> = Tensor::random([40, 17], Distribution::Normal(0.0, 1.0), &dev);
    let a = elu(x.clone());
    let r = burn::tensor::activation::elu(x.clone(), 1.0);
    assert!(max_diff(&to_vec(a.clone()), &to_vec(r.clone())) < 1e-6);
    let ga = x.grad(&(a * w.clone()).sum().backward()).unwrap();
    let gr = x.grad(&(r * w).sum().backward()).unwrap();
    assert!(max_diff(&to_vec(ga), &to_vec(gr)) < 1e-5);
}

#[test]
fn fused_sigmoid_and_tanh_match_burn_in_value_and_gradient() {
    let dev = cpu_autodiff();
    dev.seed(9);
    // Wide enough to saturate both (|x| up to ~40): no overflow, gradients → 0.
    let x: Tensor<2> =
        Tensor::random([64, 33], Distribution::Normal(0.0, 8.0), &dev).require_grad();
    let w: Tensor<2> = Tensor::random([64, 33], Distribution::Normal(0.0, 1.0), &dev);
    for (fused, reference) in [
        (
            sigmoid(x.clone()),
            burn::tensor::activation::sigmoid(x.clone()),
        ),
        (tanh(x.clone()), x.clone().tanh()),
    ] {
        let fv = to_vec(fused.clone());
        assert!(fv.iter().all(|v| v.is_finite()));
        assert!(max_diff(&fv, &to_vec(reference.clone())) < 1e-6);
        let gf = x.grad(&(fused * w.clone()).sum().backward()).unwrap();
        let gr = x.grad(&(reference * w.clone()).sum().backward()).unwrap();
        assert!(max_diff(&to_vec(gf), &to_vec(gr)) < 1e-5);
    }
}
