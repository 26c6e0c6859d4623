//! Recipes: the ordered fields of a data package, agreed in setup.

use super::types::{input_kind, output_kind, Kind, Reader, Value};
use super::RtdeError;

/// The fields of one output or input recipe, in package order.
#[derive(Debug, Clone, PartialEq)]
pub struct Recipe {
    pub id: u8,
    pub names: Vec<String>,
    pub kinds: Vec<Kind>,
}

/// Whether a recipe is for outputs (controller → client) or inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    Output,
    Input,
}

/// The controller's answer to a setup request: the type of each name, or `NOT_FOUND`.
pub fn answer(side: Side, names: &[String]) -> Vec<String> {
    names
        .iter()
        .map(|n| {
            let k = match side {
                Side::Output => output_kind(n),
                Side::Input => input_kind(n),
            };
            k.map(|k| k.name().to_string())
                .unwrap_or_else(|| "NOT_FOUND".to_string())
        })
        .collect()
}

impl Recipe {
    /// A recipe from a setup reply; `NOT_FOUND`, `IN_USE` or an unknown type is an error
    /// naming the variable.
    pub fn from_reply(id: u8, names: &[String], types: &[String]) -> Result<Recipe, RtdeError> {
        if names.len() != types.len() {
            return Err(RtdeError::Protocol(format!(
                "setup reply has {} types for {} names",
                types.len(),
                names.len()
            )));
        }
        let kinds = names
            .iter()
            .zip(types)
            .map(|(n, t)| {
                Kind::from_name(t).ok_or_else(|| RtdeError::Variable {
                    name: n.clone(),
                    answer: t.clone(),
                })
            })
            .collect::<Result<_, _>>()?;
        Ok(Recipe {
            id,
            names: names.to_vec(),
            kinds,
        })
    }

    /// Bytes of one package's fields.
    pub fn size(&self) -> usize {
        self.kinds.iter().map(|k| k.size()).sum()
    }

    /// The fields of a package payload (after the recipe id); the payload must be exactly the
    /// recipe's size.
    pub fn decode(&self, payload: &[u8]) -> Result<Vec<Value>, RtdeError> {
        if payload.len() != self.size() {
            return Err(RtdeError::Protocol(format!(
                "data package of {} bytes for a recipe of {} bytes",
                payload.len(),
                self.size()
            )));
        }
        let mut r = Reader::new(payload);
        self.kinds
            .iter()
            .map(|k| Value::decode(*k, &mut r))
            .collect()
    }

    /// Encode `values` (one per field, of the field's kind).
    pub fn encode(&self, values: &[Value]) -> Result<Vec<u8>, RtdeError> {
        if values.len() != self.kinds.len() {
            return Err(RtdeError::Protocol(format!(
                "{} values for a recipe of {} fields",
                values.len(),
                self.kinds.len()
            )));
        }
        let mut out = Vec::with_capacity(self.size());
        for ((v, k), n) in values.iter().zip(&self.kinds).zip(&self.names) {
            if v.kind() != *k {
                return Err(RtdeError::Variable {
                    name: n.clone(),
                    answer: format!("a {:?} value for a {} field", v.kind(), k.name()),
                });
            }
            v.encode(&mut out);
        }
        Ok(out)
    }

    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }
}
