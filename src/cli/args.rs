//! Parsing of numeric list arguments such as `--q 0,-1.57,0,0,0,0`.

use super::error::CalmError;

/// Parse `n` comma-separated finite numbers for argument `arg`.
pub fn parse_vec(arg: &str, text: &str, n: usize) -> Result<Vec<f64>, CalmError> {
    let parts: Vec<&str> = text
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect();
    if parts.len() != n {
        return Err(CalmError::arg(
            arg,
            format!(
                "expected {n} comma-separated values, got {} in '{text}'",
                parts.len()
            ),
        ));
    }
    parts
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let v: f64 = p
                .parse()
                .map_err(|_| CalmError::arg(arg, format!("value {i} '{p}' is not a number")))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(CalmError::arg(
                    arg,
                    format!("value {i} is not finite ({p})"),
                ))
            }
        })
        .collect()
}
