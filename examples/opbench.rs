use burn::tensor::{Distribution, Tensor};
use std::time::Instant;
fn time<F: FnMut()>(name: &str, mut f: F) {
    f();
    let t = Instant::now();
    for _ in 0..5 { f(); }
    println!("{name:30} {:8.2} ms", t.elapsed().as_secs_f64() * 1e3 / 5.0);
}
fn main() {
    let dev = calm::nn::cpu_autodiff();
    let x: Tensor<2> = Tensor::random([7680, 512], Distribution::Normal(0.0, 1.0), &dev).require_grad();
    time("native gelu fwd+bwd", || { let y = burn::tensor::activation::gelu(x.clone()); let _ = y.sum().backward(); });
    time("tanh gelu (calm) fwd+bwd", || { let y = calm::nn::gelu(x.clone()); let _ = y.sum().backward(); });
    time("x*sigmoid_native(1.702x)", || { let y = x.clone() * burn::tensor::activation::sigmoid(x.clone().mul_scalar(1.702)); let _ = y.sum().backward(); });
    time("x*sigmoid_calm(1.702x)", || { let y = x.clone() * calm::nn::sigmoid(x.clone().mul_scalar(1.702)); let _ = y.sum().backward(); });
    time("tanh-gelu native sigmoid", || { let u = x.clone()*x.clone(); let inner = x.clone() * u.mul_scalar(0.044715*1.5957691).add_scalar(1.5957691); let y = x.clone() * burn::tensor::activation::sigmoid(inner); let _ = y.sum().backward(); });
    time("relu", || { let y = burn::tensor::activation::relu(x.clone()); let _ = y.sum().backward(); });
    let s: Tensor<4> = Tensor::random([64, 8, 120, 120], Distribution::Normal(0.0, 1.0), &dev).require_grad();
    let bias: Tensor<4> = Tensor::zeros([1,1,120,120], &dev);
    time("softmax [64,8,120,120]", || { let y = burn::tensor::activation::softmax(s.clone(), 3); let _ = (y * s.clone()).sum().backward(); });
    time("bias+softmax", || { let y = burn::tensor::activation::softmax(s.clone() + bias.clone(), 3); let _ = (y * s.clone()).sum().backward(); });
    time("mul only", || { let _ = (s.clone() * s.clone()).sum().backward(); });
}
