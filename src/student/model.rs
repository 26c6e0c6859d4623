//! The stage-aware GRU student (paper § "Stage Aware Student and DAgger"): a per-step encoder of
//! o^D, a multi-layer GRU over the K-step history, an action head and a stage head on the final
//! state.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::nn::{elu, linear_stack, FusedGru, FusedGruConfig};
use crate::task::OBS_D;

/// The student's sizes (stored in `student.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudentArch {
    /// Per-step encoder width (paper 256).
    pub encoder: usize,
    /// GRU width and layers (paper 256 × 2).
    pub hidden: usize,
    pub layers: usize,
    /// Hidden widths of the action head before its 6 outputs (paper [256, 256]).
    pub action_head: Vec<usize>,
    /// Hidden widths of the stage head before its 3 logits (paper [128]); the head is trained
    /// only with a stage loss weight > 0.
    pub stage_head: Vec<usize>,
}

impl StudentArch {
    /// The sizes of a config's `[student]` section.
    pub fn from_section(s: &crate::config::StudentSection) -> Self {
        StudentArch {
            encoder: s.encoder,
            hidden: s.hidden,
            layers: s.layers,
            action_head: s.action_head.clone(),
            stage_head: s.stage_head.clone(),
        }
    }

    pub fn validate(&self) -> Result<(), super::StudentError> {
        if self.encoder == 0
            || self.hidden == 0
            || self.layers == 0
            || self.action_head.contains(&0)
            || self.stage_head.contains(&0)
        {
            return Err(super::StudentError::Data(
                "student sizes must be positive".into(),
            ));
        }
        Ok(())
    }

    pub fn init(&self, dev: &Device) -> StudentNet {
        let (act, a_out) = linear_stack(self.hidden, &self.action_head, dev);
        let (stage, s_out) = linear_stack(self.hidden, &self.stage_head, dev);
        StudentNet {
            encoder: LinearConfig::new(OBS_D, self.encoder).init(dev),
            gru: FusedGruConfig {
                input: self.encoder,
                hidden: self.hidden,
                layers: self.layers,
            }
            .init(dev),
            act,
            act_out: LinearConfig::new(a_out, 6).init(dev),
            stage,
            stage_out: LinearConfig::new(s_out, 3).init(dev),
        }
    }
}

#[derive(Module, Debug)]
pub struct StudentNet {
    encoder: Linear,
    gru: FusedGru,
    act: Vec<Linear>,
    act_out: Linear,
    stage: Vec<Linear>,
    stage_out: Linear,
}

/// The student's layers, borrowed (for freezing).
pub(crate) struct Parts<'a> {
    pub encoder: &'a Linear,
    pub act: &'a [Linear],
    pub act_out: &'a Linear,
    pub stage: &'a [Linear],
    pub stage_out: &'a Linear,
}

impl StudentNet {
    pub(crate) fn gru(&self) -> &FusedGru {
        &self.gru
    }
    pub(crate) fn parts(&self) -> Parts<'_> {
        Parts {
            encoder: &self.encoder,
            act: &self.act,
            act_out: &self.act_out,
            stage: &self.stage,
            stage_out: &self.stage_out,
        }
    }

    /// `x` [B, K, 34] normalised histories → (actions [B, 6] in (−1, 1), stage logits [B, 3]).
    pub fn forward(&self, x: Tensor<3>) -> (Tensor<2>, Tensor<2>) {
        let [b, k, c] = x.dims();
        // The history is data (never tracked), so slicing it per step costs no backward work.
        let steps: Vec<Tensor<2>> = (0..k)
            .map(|t| {
                elu(self
                    .encoder
                    .forward(x.clone().narrow(1, t, 1).reshape([b, c])))
            })
            .collect();
        let h = self
            .gru
            .forward_tail(steps, 1)
            .pop()
            .expect("a history of at least one step");
        let mut a = h.clone();
        for l in &self.act {
            a = elu(l.forward(a));
        }
        let mut s = h;
        for l in &self.stage {
            s = elu(l.forward(s));
        }
        (
            crate::nn::tanh(self.act_out.forward(a)),
            self.stage_out.forward(s),
        )
    }
}
