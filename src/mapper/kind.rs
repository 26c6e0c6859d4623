//! The mapper kinds: the linear baseline and the three learned networks.

use serde::{Deserialize, Serialize};

/// Every mapper kind `calm` trains and evaluates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    /// Per-joint least-squares scaling of τ^sim (the baseline).
    Linear,
    /// MLP on the flattened history.
    Mlp,
    /// Multi-layer GRU, forecast from its final state.
    Gru,
    /// The paper's causal Transformer, forecast from the final token.
    Transformer,
}

/// The learned kinds (trained on burn).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LearnedKind {
    Mlp,
    Gru,
    Transformer,
}

impl Kind {
    pub const ALL: [Kind; 4] = [Kind::Linear, Kind::Mlp, Kind::Gru, Kind::Transformer];

    pub fn name(self) -> &'static str {
        match self {
            Kind::Linear => "linear",
            Kind::Mlp => "mlp",
            Kind::Gru => "gru",
            Kind::Transformer => "transformer",
        }
    }

    /// The learned kind, `None` for the linear baseline.
    pub fn learned(self) -> Option<LearnedKind> {
        match self {
            Kind::Linear => None,
            Kind::Mlp => Some(LearnedKind::Mlp),
            Kind::Gru => Some(LearnedKind::Gru),
            Kind::Transformer => Some(LearnedKind::Transformer),
        }
    }
}

impl LearnedKind {
    pub const ALL: [LearnedKind; 3] =
        [LearnedKind::Mlp, LearnedKind::Gru, LearnedKind::Transformer];

    pub fn name(self) -> &'static str {
        Kind::from(self).name()
    }
}

impl From<LearnedKind> for Kind {
    fn from(k: LearnedKind) -> Kind {
        match k {
            LearnedKind::Mlp => Kind::Mlp,
            LearnedKind::Gru => Kind::Gru,
            LearnedKind::Transformer => Kind::Transformer,
        }
    }
}

/// A model description (architecture, normalisation) that cannot be a working mapper.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidModel(pub String);

/// A name that is not a mapper kind.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown mapper kind '{0}' (linear, mlp, gru or transformer)")]
pub struct UnknownKind(pub String);

impl std::str::FromStr for Kind {
    type Err = UnknownKind;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Kind::ALL
            .into_iter()
            .find(|k| k.name() == s.to_ascii_lowercase())
            .ok_or_else(|| UnknownKind(s.to_string()))
    }
}

impl std::fmt::Display for Kind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_names_are_errors() {
        for k in Kind::ALL {
            assert_eq!(k.name().parse::<Kind>(), Ok(k));
            assert_eq!(k.learned().map(Kind::from).unwrap_or(Kind::Linear), k);
        }
        assert_eq!("GRU".parse::<Kind>(), Ok(Kind::Gru));
        assert!("lstm".parse::<Kind>().is_err());
    }
}
