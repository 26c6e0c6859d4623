//! The layering of docs/ARCHITECTURE.md holds in the code: no module imports one of a higher
//! layer (or of its own layer), so the import graph has no cycle; every module is in the table.

use std::collections::BTreeMap;
use std::path::Path;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// `layer N  a  b(…)  c` lines of the architecture document's layer table.
fn layer_table() -> BTreeMap<String, usize> {
    let text = std::fs::read_to_string(Path::new(ROOT).join("docs/ARCHITECTURE.md")).unwrap();
    let mut out = BTreeMap::new();
    for line in text.lines() {
        let Some(rest) = line.trim_start().strip_prefix("layer ") else {
            continue;
        };
        let mut words = rest.split_whitespace();
        let Some(n) = words.next().and_then(|w| w.parse::<usize>().ok()) else {
            continue;
        };
        for w in words {
            let name: String = w
                .chars()
                .take_while(|c| c.is_ascii_lowercase() || *c == '_')
                .collect();
            if !name.is_empty() && !out.contains_key(&name) {
                out.insert(name, n);
            }
        }
    }
    out
}

/// The modules a source text names through `crate::…` paths, `use crate::{a, b::c}` groups
/// included.
fn crate_refs(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(i) = rest.find("crate::") {
        rest = &rest[i + "crate::".len()..];
        if let Some(group) = rest.strip_prefix('{') {
            // Top-level names of the group (nested groups belong to their first segment).
            let mut depth = 0;
            let mut word = String::new();
            let mut at_start = true;
            for c in group.chars() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => break,
                    '}' => depth -= 1,
                    ',' if depth == 0 => at_start = true,
                    c if depth == 0 && at_start && (c.is_ascii_alphanumeric() || c == '_') => {
                        word.push(c)
                    }
                    _ => {
                        if !word.is_empty() {
                            out.push(std::mem::take(&mut word));
                            at_start = false;
                        }
                    }
                }
            }
            if !word.is_empty() {
                out.push(word);
            }
        } else {
            let name: String = rest
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            out.push(name);
        }
    }
    out
}

#[test]
fn no_module_imports_one_of_its_own_or_a_higher_layer() {
    let layers = layer_table();
    assert!(layers.len() >= 10, "layer table not found: {layers:?}");
    let src = Path::new(ROOT).join("src");
    let mut violations = Vec::new();
    for entry in std::fs::read_dir(&src).unwrap() {
        let path = entry.unwrap().path();
        let module = path.file_stem().unwrap().to_string_lossy().to_string();
        if module == "lib" || module == "main" {
            continue;
        }
        let Some(&own) = layers.get(&module) else {
            violations.push(format!("module '{module}' is not in the layer table"));
            continue;
        };
        let files: Vec<_> = if path.is_dir() {
            walk(&path)
        } else {
            vec![path.clone()]
        };
        for f in files {
            let text = std::fs::read_to_string(&f).unwrap();
            for r in crate_refs(&text) {
                if r == module {
                    continue;
                }
                match layers.get(&r) {
                    Some(&l) if l < own => {}
                    Some(&l) => violations.push(format!(
                        "{} (layer {own}) imports {r} (layer {l})",
                        f.strip_prefix(ROOT).unwrap_or(&f).display()
                    )),
                    None => violations.push(format!(
                        "{} names crate::{r}, which is not in the layer table",
                        f.strip_prefix(ROOT).unwrap_or(&f).display()
                    )),
                }
            }
        }
    }
    assert!(violations.is_empty(), "{}", violations.join("\n"));
}

fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
    out
}

#[test]
fn the_import_scanner_sees_groups_and_paths() {
    let refs =
        crate_refs("use crate::{a::X, b::{c, d}};\nuse crate::e::F;\nfn f() { crate::g::h(); }");
    assert_eq!(refs, ["a", "b", "e", "g"]);
}
