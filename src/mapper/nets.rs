//! The learned mappers on burn: an MLP on the flattened history, a GRU, and the paper's causal
//! Transformer (docs/CONTRACT.md §4). Inputs are normalised windows `[B, H, W]` (W = 30, plus six
//! per hysteresis width: `Normalization::row_width`); outputs normalised forecasts `[B, F, 6]`
//! (F steps of the six currents).

use burn::module::{Module, Param};
use burn::nn::{
    Dropout, DropoutConfig, Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig,
};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use super::frozen::{FrozenBlock, FrozenCore, FrozenNet};
use super::kind::{InvalidModel, LearnedKind};
use crate::nn::host::{dense, Norm};
use crate::nn::{causal_softmax, elu, gelu, FusedGru, FusedGruConfig};

/// Architecture of a learned mapper (stored in `model.json`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "net", rename_all = "lowercase", deny_unknown_fields)]
pub enum Arch {
    Mlp {
        hidden: Vec<usize>,
    },
    /// `encoder`: widths of a per-step ELU encoder before the GRU, `head`: widths of an ELU MLP
    /// on its final state before the forecast (both empty in older folders: the window's rows
    /// enter the GRU as they are and a linear map reads its state); `skip_input`: the head
    /// reads the latest encoded row beside the state (false in older folders).
    Gru {
        hidden: usize,
        layers: usize,
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        encoder: Vec<usize>,
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        head: Vec<usize>,
        #[serde(default, skip_serializing_if = "std::ops::Not::not")]
        skip_input: bool,
    },
    /// `dropout` (training only) on the embedding and on each residual branch; `pos_init_std`
    /// the initial spread of the learned positional table (training only; older folders: 0.02);
    /// `patch` the window rows per token (older folders: 1, a token per sample).
    Transformer {
        d_model: usize,
        layers: usize,
        heads: usize,
        d_ff: usize,
        #[serde(default)]
        dropout: f64,
        #[serde(default = "legacy_pos_init_std")]
        pos_init_std: f64,
        #[serde(default = "one_row")]
        patch: usize,
    },
}

/// The shape of a network's input window: `rows` (H) of `width` values each (the encoding's
/// `Normalization::row_width`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WindowShape {
    pub rows: usize,
    pub width: usize,
}

/// How a profile trains one learned kind.
#[derive(Debug, Clone, PartialEq)]
pub struct Recipe {
    pub arch: Arch,
    pub lr: f64,
    pub dense: usize,
    pub schedule: crate::config::LrSchedule,
    /// The epoch budget (the model's own, else `[mapper] max_epochs`).
    pub max_epochs: usize,
    /// The load channels' velocity (the model's own, else `[mapper] load_channel_velocity`;
    /// `None` at 0 = none).
    pub load_channels: Option<f64>,
}

fn legacy_pos_init_std() -> f64 {
    0.02
}

fn one_row() -> usize {
    1
}

impl Recipe {
    /// The profile's recipe for a learned kind: architecture, lr, dense-supervision positions
    /// (the MLP: 1), schedule, epoch budget and load channels (the model's own, else
    /// `[mapper]`'s).
    pub fn for_kind(kind: LearnedKind, cfg: &crate::config::MapperSection) -> Recipe {
        let t = &cfg.transformer;
        let own = |s: Option<crate::config::LrSchedule>| s.unwrap_or(cfg.lr_schedule);
        let epochs = |e: Option<usize>| e.unwrap_or(cfg.max_epochs);
        let load =
            |v: Option<f64>| Some(v.unwrap_or(cfg.load_channel_velocity)).filter(|v| *v > 0.0);
        match kind {
            LearnedKind::Mlp => Recipe {
                arch: Arch::Mlp {
                    hidden: cfg.mlp.hidden.clone(),
                },
                lr: cfg.mlp.lr,
                dense: 1,
                schedule: own(cfg.mlp.lr_schedule),
                max_epochs: epochs(cfg.mlp.max_epochs),
                load_channels: load(cfg.mlp.load_channel_velocity),
            },
            LearnedKind::Gru => Recipe {
                arch: Arch::Gru {
                    hidden: cfg.gru.hidden,
                    layers: cfg.gru.layers,
                    encoder: cfg.gru.encoder.clone(),
                    head: cfg.gru.head.clone(),
                    skip_input: cfg.gru.skip_input,
                },
                lr: cfg.gru.lr,
                dense: cfg.gru.dense_positions,
                schedule: own(cfg.gru.lr_schedule),
                max_epochs: epochs(cfg.gru.max_epochs),
                load_channels: load(cfg.gru.load_channel_velocity),
            },
            LearnedKind::Transformer => Recipe {
                arch: Arch::Transformer {
                    d_model: t.d_model,
                    layers: t.layers,
                    heads: t.heads,
                    d_ff: t.d_ff,
                    dropout: t.dropout,
                    pos_init_std: t.pos_init_std,
                    patch: t.patch,
                },
                lr: t.lr,
                dense: t.dense_positions,
                schedule: own(t.lr_schedule),
                max_epochs: epochs(t.max_epochs),
                load_channels: load(t.load_channel_velocity),
            },
        }
    }
}

impl Arch {
    pub fn kind(&self) -> LearnedKind {
        match self {
            Arch::Mlp { .. } => LearnedKind::Mlp,
            Arch::Gru { .. } => LearnedKind::Gru,
            Arch::Transformer { .. } => LearnedKind::Transformer,
        }
    }

    pub fn name(&self) -> &'static str {
        self.kind().name()
    }
    /// Whether this is a working network for windows of `history` rows.
    pub fn validate(&self, history: usize) -> Result<(), InvalidModel> {
        let bad = |m: String| Err(InvalidModel(m));
        match self {
            Arch::Mlp { hidden } if hidden.is_empty() || hidden.contains(&0) => {
                bad("mlp.hidden must list positive widths".into())
            }
            Arch::Gru { hidden, layers, .. } if *hidden == 0 || *layers == 0 => {
                bad("gru hidden and layers must be > 0".into())
            }
            Arch::Gru { encoder, head, .. } if encoder.contains(&0) || head.contains(&0) => {
                bad("gru encoder and head widths must be > 0".into())
            }
            Arch::Transformer {
                d_model,
                layers,
                heads,
                d_ff,
                ..
            } if *d_model == 0
                || *layers == 0
                || *heads == 0
                || *d_ff == 0
                || d_model % heads != 0 =>
            {
                bad(format!(
                    "transformer needs positive sizes and d_model ({d_model}) divisible by \
                     heads ({heads})"
                ))
            }
            Arch::Transformer { dropout, .. } if !(0.0..0.9).contains(dropout) => bad(format!(
                "transformer dropout must be in [0, 0.9), got {dropout}"
            )),
            Arch::Transformer { pos_init_std, .. }
                if !(*pos_init_std > 0.0 && pos_init_std.is_finite()) =>
            {
                bad(format!(
                    "transformer pos_init_std must be > 0, got {pos_init_std}"
                ))
            }
            Arch::Transformer { patch, .. } if *patch == 0 || !history.is_multiple_of(*patch) => {
                bad(format!(
                    "transformer patch {patch} must be ≥ 1 and divide the history ({history})"
                ))
            }
            _ => Ok(()),
        }
    }
    /// The network for windows of `window` (a patched Transformer: its rows must be a
    /// multiple of the patch).
    pub fn init(&self, window: WindowShape, horizon: usize, dev: &Device) -> Net {
        let core = match self {
            Arch::Mlp { hidden } => Core::Mlp(MlpNet::new(window, horizon, hidden, dev)),
            Arch::Gru {
                hidden,
                layers,
                encoder,
                head,
                skip_input,
            } => Core::Gru(GruNet::new(
                window.width,
                horizon,
                [*hidden, *layers],
                [encoder, head],
                *skip_input,
                dev,
            )),
            Arch::Transformer {
                d_model,
                layers,
                heads,
                d_ff,
                dropout,
                pos_init_std,
                patch,
            } => Core::Transformer(TransformerNet::new(
                window,
                horizon,
                [*d_model, *layers, *heads, *d_ff, *patch],
                *dropout,
                *pos_init_std,
                dev,
            )),
        };
        Net {
            core,
            skip_gain: Param::from_tensor(Tensor::zeros([1, 1, 6], dev)),
            skip_bias: Param::from_tensor(Tensor::zeros([1, 1, 6], dev)),
        }
    }
}

// One network per model; the variants are burn modules of different sizes by nature.
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum Core {
    Mlp(MlpNet),
    Gru(GruNet),
    Transformer(TransformerNet),
}

/// A learned mapper: the network's forecast plus a per-joint linear skip from the latest
/// simulated effort (in normalised units, initialised from the least-squares baseline and
/// trained with the rest), so the network learns what the linear map of τ^sim misses.
#[derive(Module, Debug)]
pub struct Net {
    core: Core,
    skip_gain: Param<Tensor<3>>,
    skip_bias: Param<Tensor<3>>,
}

impl Net {
    /// `x` [B, H, W] → `[B, F, 6]`, the forecast from the window's final token.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.forward_tail(x, 1)
    }

    /// The forecasts from each of the window's last `k` tokens, `[B·k, F, 6]` (window-major):
    /// token T − k + i forecasts from the inputs up to itself only (the GRU's state there, the
    /// Transformer's causal attention), so every one is a causal prediction of its own future —
    /// the dense supervision of training. `k = 1` is [`Self::forward`]; the MLP has only that.
    pub fn forward_tail(&self, x: Tensor<3>, k: usize) -> Tensor<3> {
        let [b, t, _] = x.dims();
        assert!(k >= 1 && k <= t, "forward_tail: k = {k} outside 1..={t}");
        let tau = x
            .clone()
            .narrow(1, t - k, k)
            .narrow(2, 24, 6)
            .reshape([b * k, 1, 6]);
        let skip = tau * self.skip_gain.val() + self.skip_bias.val();
        let base = match &self.core {
            Core::Mlp(m) => {
                assert_eq!(k, 1, "the MLP forecasts from the whole window only");
                m.forward(x)
            }
            Core::Gru(m) => m.forward_tail(x, k),
            Core::Transformer(m) => m.forward_tail(x, k),
        };
        base + skip
    }

    /// The network as a burn-free [`FrozenNet`] for windows of `history` steps (the streaming
    /// path: no allocation per inference, the calling thread only).
    pub fn freeze(&self, history: usize) -> FrozenNet {
        let six = |p: &Param<Tensor<3>>| -> [f32; 6] {
            let v = crate::nn::to_vec(p.val());
            std::array::from_fn(|j| v[j])
        };
        let core = match &self.core {
            Core::Mlp(m) => FrozenCore::Mlp {
                layers: m.layers.iter().map(dense).collect(),
                head: dense(&m.head),
            },
            Core::Gru(m) => {
                let (ih, hh) = m.gru.linears();
                FrozenCore::Gru {
                    encoder: m.encoder.iter().map(dense).collect(),
                    ih: ih.iter().map(dense).collect(),
                    hh: hh.iter().map(dense).collect(),
                    head_layers: m.head_layers.iter().map(dense).collect(),
                    head: dense(&m.head),
                    skip_input: m.skip_input,
                }
            }
            Core::Transformer(m) => {
                let pos = m.pos.val();
                let [pos_rows, _] = pos.dims();
                FrozenCore::Transformer {
                    embed: dense(&m.embed),
                    embed_ln: norm(&m.embed_ln),
                    pos: crate::nn::to_vec(pos),
                    pos_rows,
                    patch: m.patch,
                    blocks: m
                        .blocks
                        .iter()
                        .map(|b| FrozenBlock {
                            ln1: norm(&b.ln1),
                            qkv: dense(&b.qkv),
                            out: dense(&b.out),
                            ln2: norm(&b.ln2),
                            ff1: dense(&b.ff1),
                            ff2: dense(&b.ff2),
                            heads: b.heads,
                        })
                        .collect(),
                    ln_f: norm(&m.ln_f),
                    head: dense(&m.head),
                }
            }
        };
        FrozenNet::new(core, six(&self.skip_gain), six(&self.skip_bias), history)
    }

    /// Set the skip to a per-joint map y_n = gain·τ_n + bias (normalised units).
    pub fn with_skip(mut self, gain: [f32; 6], bias: [f32; 6]) -> Self {
        let dev = self.skip_gain.val().device();
        self.skip_gain = Param::from_tensor(crate::nn::tensor3(gain.to_vec(), [1, 1, 6], &dev));
        self.skip_bias = Param::from_tensor(crate::nn::tensor3(bias.to_vec(), [1, 1, 6], &dev));
        self
    }
}

fn norm(l: &LayerNorm) -> Norm {
    Norm::new(
        crate::nn::to_vec(l.gamma.val()),
        l.beta.as_ref().map(|b| crate::nn::to_vec(b.val())),
    )
}

#[derive(Module, Debug)]
pub struct MlpNet {
    layers: Vec<Linear>,
    head: Linear,
    horizon: usize,
}

impl MlpNet {
    fn new(window: WindowShape, horizon: usize, hidden: &[usize], dev: &Device) -> Self {
        let (layers, d) = crate::nn::linear_stack(window.rows * window.width, hidden, dev);
        MlpNet {
            layers,
            head: LinearConfig::new(d, horizon * 6).init(dev),
            horizon,
        }
    }
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, h, c] = x.dims();
        let mut z = x.reshape([b, h * c]);
        for l in &self.layers {
            z = elu(l.forward(z));
        }
        self.head.forward(z).reshape([b, self.horizon, 6])
    }
}

/// A GRU with an optional per-step ELU encoder before it and an optional ELU MLP between its
/// top state and the linear forecast (the paper's student is built this way: per-step encoder,
/// two-layer GRU, MLP heads). With `skip_input` the head reads the latest encoded row beside the
/// state: the newest sample reaches the forecast without passing through the recurrence.
#[derive(Module, Debug)]
pub struct GruNet {
    encoder: Vec<Linear>,
    gru: FusedGru,
    head_layers: Vec<Linear>,
    head: Linear,
    horizon: usize,
    skip_input: bool,
}

impl GruNet {
    /// `size` = [hidden, layers]; `mlps` = [encoder widths, head widths].
    fn new(
        input: usize,
        horizon: usize,
        [hidden, layers]: [usize; 2],
        [encoder, head]: [&[usize]; 2],
        skip_input: bool,
        dev: &Device,
    ) -> Self {
        let (encoder, input) = crate::nn::linear_stack(input, encoder, dev);
        let read = hidden + if skip_input { input } else { 0 };
        let (head_layers, top) = crate::nn::linear_stack(read, head, dev);
        GruNet {
            skip_input,
            encoder,
            gru: FusedGruConfig {
                input,
                hidden,
                layers,
            }
            .init(dev),
            head_layers,
            head: LinearConfig::new(top, horizon * 6).init(dev),
            horizon,
        }
    }
    /// The head on the top layer's state at each of the last `k` steps: `[B·k, F, 6]`.
    fn forward_tail(&self, x: Tensor<3>, k: usize) -> Tensor<3> {
        let [b, h, c] = x.dims();
        // The window is data (never tracked), so slicing it per step costs no backward work;
        // the encoder then runs per step too (slicing an encoded, tracked sequence would make
        // each slice's backward write a whole window).
        let steps = (0..h)
            .map(|t| {
                let mut z = x.clone().narrow(1, t, 1).reshape([b, c]);
                for l in &self.encoder {
                    z = elu(l.forward(z));
                }
                z
            })
            .collect::<Vec<_>>();
        let latest = self.skip_input.then(|| {
            let rows = steps[h - k..].to_vec();
            let width = rows[0].dims()[1];
            Tensor::stack::<3>(rows, 1).reshape([b * k, width])
        });
        let states = self.gru.forward_tail(steps, k);
        let top = if k == 1 {
            states.into_iter().next().expect("one state")
        } else {
            Tensor::stack::<3>(states, 1).reshape([b * k, self.gru.hidden()])
        };
        let mut top = match latest {
            Some(z) => Tensor::cat(vec![top, z], 1),
            None => top,
        };
        for l in &self.head_layers {
            top = elu(l.forward(top));
        }
        self.head.forward(top).reshape([b * k, self.horizon, 6])
    }
}

/// One pre-norm encoder layer: x + Attn(LN(x)), then x + FFN(LN(x)); fused QKV projection.
#[derive(Module, Debug)]
pub struct Block {
    ln1: LayerNorm,
    qkv: Linear,
    out: Linear,
    ln2: LayerNorm,
    ff1: Linear,
    ff2: Linear,
    drop: Dropout,
    heads: usize,
}

impl Block {
    fn new(d: usize, heads: usize, d_ff: usize, dropout: f64, dev: &Device) -> Self {
        Block {
            ln1: LayerNormConfig::new(d).init(dev),
            qkv: LinearConfig::new(d, 3 * d).init(dev),
            out: LinearConfig::new(d, d).init(dev),
            ln2: LayerNormConfig::new(d).init(dev),
            ff1: LinearConfig::new(d, d_ff).init(dev),
            ff2: LinearConfig::new(d_ff, d).init(dev),
            drop: DropoutConfig::new(dropout).init(),
            heads,
        }
    }

    /// `x` [B, T, D], causally masked; the outputs of the last `queries` tokens only
    /// (`[B, queries, D]`): each the exact value of the full layer at that token, as causal
    /// attention lets no token see a later one (the final layer computes just the tokens the
    /// head reads).
    fn forward(&self, x: Tensor<3>, queries: usize) -> Tensor<3> {
        let [b, t, d] = x.dims();
        let (hd, dk) = (self.heads, d / self.heads);
        let qkv = self.qkv.forward(self.ln1.forward(x.clone()));
        let mut parts = qkv.chunk(3, 2);
        let v = parts.pop().expect("v");
        let k = parts.pop().expect("k");
        let mut q = parts.pop().expect("q");
        let split = |z: Tensor<3>, tq: usize| z.reshape([b, tq, hd, dk]).swap_dims(1, 2);
        let x_res = if queries < t {
            q = q.narrow(1, t - queries, queries);
            x.narrow(1, t - queries, queries)
        } else {
            x
        };
        let q = split(q, queries).mul_scalar(1.0 / (dk as f32).sqrt());
        let k = split(k, t);
        let v = split(v, t);
        // [B, heads, queries, T]: query i (token T − queries + i) keeps keys 0..=T − queries + i.
        let att = causal_softmax(q.matmul(k.swap_dims(2, 3)));
        let ctx = att.matmul(v).swap_dims(1, 2).reshape([b, queries, d]);
        let x = x_res + self.drop.forward(self.out.forward(ctx));
        let y = self
            .ff2
            .forward(gelu(self.ff1.forward(self.ln2.forward(x.clone()))));
        x + self.drop.forward(y)
    }
}

#[derive(Module, Debug)]
pub struct TransformerNet {
    embed: Linear,
    embed_ln: LayerNorm,
    pos: Param<Tensor<2>>,
    blocks: Vec<Block>,
    ln_f: LayerNorm,
    head: Linear,
    drop: Dropout,
    horizon: usize,
    /// Window rows per token.
    patch: usize,
}

impl TransformerNet {
    /// `size` = [d_model, layers, heads, d_ff, patch]; the window's rows a multiple of the patch.
    fn new(
        window: WindowShape,
        horizon: usize,
        size: [usize; 5],
        dropout: f64,
        pos_std: f64,
        dev: &Device,
    ) -> Self {
        let [d, layers, heads, d_ff, patch] = size;
        let history = window.rows;
        assert!(
            patch >= 1 && history.is_multiple_of(patch),
            "patch {patch} must divide the history ({history})"
        );
        TransformerNet {
            embed: LinearConfig::new(window.width * patch, d).init(dev),
            embed_ln: LayerNormConfig::new(d).init(dev),
            pos: Initializer::Normal {
                mean: 0.0,
                std: pos_std,
            }
            .init([history / patch, d], dev),
            blocks: (0..layers)
                .map(|_| Block::new(d, heads, d_ff, dropout, dev))
                .collect(),
            ln_f: LayerNormConfig::new(d).init(dev),
            head: LinearConfig::new(d, horizon * 6).init(dev),
            drop: DropoutConfig::new(dropout).init(),
            horizon,
            patch,
        }
    }

    /// The head on each of the last `k` tokens: `[B·k, F, 6]`. With patches the window's rows
    /// are grouped p at a time from the oldest (row-major, so the reshape moves no data) and
    /// only the final token forecasts (`k = 1`).
    fn forward_tail(&self, x: Tensor<3>, k: usize) -> Tensor<3> {
        let [b, rows, c] = x.dims();
        let p = self.patch;
        assert!(
            rows.is_multiple_of(p) && (p == 1 || k == 1),
            "forward_tail: {rows} rows in patches of {p}, k = {k}"
        );
        let t = rows / p;
        let x = if p > 1 { x.reshape([b, t, c * p]) } else { x };
        let pos = self.pos.val();
        let [h, d] = pos.dims();
        assert!(
            t <= h,
            "window of {t} steps exceeds the positional table ({h})"
        );
        let pos = pos.narrow(0, h - t, t).reshape([1, t, d]);
        let mut z = self
            .drop
            .forward(gelu(self.embed_ln.forward(self.embed.forward(x))) + pos);
        let n = self.blocks.len();
        for (i, blk) in self.blocks.iter().enumerate() {
            z = blk.forward(z, if i + 1 == n { k } else { t });
        }
        let tail = self.ln_f.forward(z).reshape([b * k, d]);
        self.head.forward(tail).reshape([b * k, self.horizon, 6])
    }
}
