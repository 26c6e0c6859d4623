//! The linear baseline: per joint, current ≈ a_j·τ^sim_j + c_j (least squares on the training
//! split), used for every forecast step.

use serde::{Deserialize, Serialize};

use super::dataset::MapperData;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct LinearMapper {
    pub slope: [f64; 6],
    pub offset: [f64; 6],
}

impl LinearMapper {
    pub fn fit(data: &MapperData) -> Self {
        let mut slope = [0.0; 6];
        let mut offset = [0.0; 6];
        for j in 0..6 {
            let n = data.train_len().max(1) as f64;
            let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
            for k in data.train_samples() {
                let x = data.x[k][24 + j];
                let y = data.y[k][j];
                sx += x;
                sy += y;
                sxx += x * x;
                sxy += x * y;
            }
            let den = n * sxx - sx * sx;
            let a = if den.abs() > 1e-12 {
                (n * sxy - sx * sy) / den
            } else {
                0.0
            };
            slope[j] = a;
            offset[j] = (sy - a * sx) / n;
        }
        LinearMapper { slope, offset }
    }

    /// Current predicted from one input sample.
    pub fn predict(&self, x: &[f64]) -> [f64; 6] {
        std::array::from_fn(|j| self.slope[j] * x[24 + j] + self.offset[j])
    }
}
