//! The Gaussian MLP actor and the critic (separate networks, ELU by default), and the log-std
//! of the action distribution as a learned, state-independent parameter.

use burn::module::{Module, Param};
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::nn::elu;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PolicyArch {
    pub obs_dim: usize,
    pub act_dim: usize,
    pub hidden: Vec<usize>,
    /// "elu" or "tanh".
    pub activation: String,
    pub init_log_std: f64,
}

#[derive(Module, Debug)]
pub struct ActorCritic {
    actor: Vec<Linear>,
    actor_out: Linear,
    critic: Vec<Linear>,
    critic_out: Linear,
    log_std: Param<Tensor<1>>,
    tanh: bool,
}

impl ActorCritic {
    pub fn new(arch: &PolicyArch, dev: &Device) -> Self {
        let (actor, da) = crate::nn::linear_stack(arch.obs_dim, &arch.hidden, dev);
        let (critic, dc) = crate::nn::linear_stack(arch.obs_dim, &arch.hidden, dev);
        // A small output layer keeps the initial policy near its mean action (zero).
        let actor_out = LinearConfig::new(da, arch.act_dim)
            .with_initializer(burn::nn::Initializer::Uniform {
                min: -0.01,
                max: 0.01,
            })
            .init(dev);
        ActorCritic {
            actor,
            actor_out,
            critic,
            critic_out: LinearConfig::new(dc, 1).init(dev),
            log_std: Param::from_tensor(Tensor::full(
                [arch.act_dim],
                arch.init_log_std as f32,
                dev,
            )),
            tanh: arch.activation == "tanh",
        }
    }

    fn act(&self, x: Tensor<2>) -> Tensor<2> {
        if self.tanh {
            crate::nn::tanh(x)
        } else {
            elu(x)
        }
    }

    /// Action means `[B, A]` for normalised observations `[B, O]`.
    pub fn mean(&self, obs: Tensor<2>) -> Tensor<2> {
        let mut z = obs;
        for l in &self.actor {
            z = self.act(l.forward(z));
        }
        self.actor_out.forward(z)
    }

    /// State values `[B]`.
    pub fn value(&self, obs: Tensor<2>) -> Tensor<1> {
        let mut z = obs;
        for l in &self.critic {
            z = self.act(l.forward(z));
        }
        let b = z.dims()[0];
        self.critic_out.forward(z).reshape([b])
    }

    /// The same networks with every log-std set to `v`.
    pub fn with_log_std(mut self, v: f32) -> Self {
        let dims = self.log_std.val().dims();
        let dev = self.log_std.val().device();
        self.log_std = Param::from_tensor(Tensor::full(dims, v, &dev));
        self
    }

    pub fn log_std(&self) -> Tensor<1> {
        self.log_std.val()
    }
}
