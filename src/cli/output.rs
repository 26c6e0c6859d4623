//! The one way a command prints its result: with `--json`, exactly one JSON object on stdout;
//! without, the human form on stdout. Progress and logs go to stderr.

use serde::Serialize;

use super::error::Result;

/// Print `value` as one JSON line (`json`), or as `human(value)`.
pub fn emit<T: Serialize>(json: bool, value: &T, human: impl FnOnce(&T) -> String) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string(value)?);
    } else {
        println!("{}", human(value));
    }
    Ok(())
}

/// The human form of a result that has no table of its own: indented JSON.
pub fn pretty<T: Serialize>(value: &T) -> String {
    serde_json::to_string_pretty(value).unwrap_or_default()
}
