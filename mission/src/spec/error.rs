//! [`SpecError`], the one error of a mission: how validation builds one (`Ctx`: the file, and
//! the checks of a number), and where in the text a TOML error is (the line, and the dotted
//! field the error is about, scanned from the text).

use crate::law::Vec3;

/// A mission-file error: which file, which field, what is wrong. Displayed on one line; an
/// error of the whole file (field `-`: it cannot be read, or is not TOML) names no field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}: {}{msg}", if field == "-" { String::new() } else { format!("{field}: ") })]
pub struct SpecError {
    pub file: String,
    pub field: String,
    pub msg: String,
}

/// The file (or mission) validation is checking: every error it builds names it.
pub(super) struct Ctx<'a> {
    pub(super) file: &'a str,
}

impl Ctx<'_> {
    pub(super) fn err(&self, field: impl Into<String>, msg: impl Into<String>) -> SpecError {
        SpecError { file: self.file.to_string(), field: field.into(), msg: msg.into() }
    }

    pub(super) fn finite(&self, field: &str, x: f64) -> Result<f64, SpecError> {
        if x.is_finite() {
            Ok(x)
        } else {
            Err(self.err(field, format!("must be a finite number, got {x}")))
        }
    }

    pub(super) fn positive(&self, field: &str, x: f64) -> Result<f64, SpecError> {
        self.finite(field, x)?;
        if x > 0.0 {
            Ok(x)
        } else {
            Err(self.err(field, format!("must be > 0, got {x}")))
        }
    }

    pub(super) fn non_negative(&self, field: &str, x: f64) -> Result<f64, SpecError> {
        self.finite(field, x)?;
        if x >= 0.0 {
            Ok(x)
        } else {
            Err(self.err(field, format!("must be ≥ 0, got {x}")))
        }
    }

    pub(super) fn fraction(&self, field: &str, x: f64) -> Result<f64, SpecError> {
        self.non_negative(field, x)?;
        if x < 1.0 {
            Ok(x)
        } else {
            Err(self.err(field, format!("must be in [0, 1), got {x}")))
        }
    }

    pub(super) fn point(&self, field: &str, p: &[f64], dim: usize) -> Result<Vec3, SpecError> {
        if p.len() != dim {
            return Err(self.err(field, format!("must have {dim} coordinates, got {}", p.len())));
        }
        for x in p {
            self.finite(field, *x)?;
        }
        Ok(Vec3::new(p[0], p[1], if dim == 3 { p[2] } else { 0.0 }))
    }

    pub(super) fn points(&self, field: &str, rows: &[Vec<f64>], dim: usize) -> Result<Vec<Vec3>, SpecError> {
        rows.iter().enumerate().map(|(i, r)| self.point(&format!("{field}[{i}]"), r, dim)).collect()
    }
}

/// Turns a TOML/serde error into one line: the line number, the field, the message.
///
/// The field is the dotted path validation uses (`control.alpha_h`, `target[1].scale`), so a
/// typo and an out-of-range value in the same key are reported under the same name.
pub(super) fn toml_error(file: &str, text: &str, e: &toml::de::Error) -> SpecError {
    let msg = e.message().replace('\n', " ");
    let (field, line) = match e.span() {
        Some(span) => {
            let start = span.start.min(text.len());
            let line_no = text[..start].matches('\n').count() + 1;
            let spanned = text.get(start..span.end.min(text.len())).unwrap_or("");
            (toml_error_field(text, start, spanned, &msg), format!("line {line_no}: "))
        }
        None => ("-".to_string(), String::new()),
    };
    SpecError { file: file.to_string(), field, msg: format!("{line}{msg}") }
}

/// The dotted path of what a TOML error at byte `start` is about: the table in force there
/// (`target[k]` for the k-th `[[target]]`) joined with the key of the `key = value` line the
/// error sits in (or whose multi-line value it sits in), or with the key a "missing field"
/// message names. `spanned` is the text serde points at: for a missing field, the header or
/// inline table that lacks it, or nothing (the top level).
fn toml_error_field(text: &str, start: usize, spanned: &str, msg: &str) -> String {
    let mut table = String::new();
    let mut array_counts: Vec<(String, usize)> = Vec::new();
    let mut key: Option<String> = None;
    let mut on_header = false;
    // Bracket depth outside strings and comments: a line that starts inside a multi-line array
    // is a continuation of the last key's value, not a header.
    let mut depth = 0usize;
    let mut offset = 0;
    for line in text.split_inclusive('\n') {
        let t = line.trim();
        if depth == 0 {
            on_header = false;
            if let Some(rest) = t.strip_prefix("[[") {
                let name = rest.split("]]").next().unwrap_or("").trim().to_string();
                let k = match array_counts.iter_mut().find(|(n, _)| *n == name) {
                    Some((_, c)) => {
                        *c += 1;
                        *c - 1
                    }
                    None => {
                        array_counts.push((name.clone(), 1));
                        0
                    }
                };
                table = format!("{name}[{k}]");
                (key, on_header) = (None, true);
            } else if let Some(rest) = t.strip_prefix('[') {
                table = rest.split(']').next().unwrap_or("").trim().to_string();
                (key, on_header) = (None, true);
            } else if let Some((k, _)) = t.split_once('=').filter(|_| !t.starts_with('#')) {
                key = Some(k.trim().to_string());
            }
        }
        if offset + line.len() > start {
            break;
        }
        offset += line.len();
        depth = bracket_depth_after(line, depth);
    }
    let join = |a: &str, b: &str| {
        if a.is_empty() {
            b.to_string()
        } else {
            format!("{a}.{b}")
        }
    };
    let missing = msg.strip_prefix("missing field `").and_then(|m| m.split('`').next());
    match (missing, key) {
        (Some(name), _) if spanned.starts_with('[') => join(&table, name),
        (Some(name), Some(k)) if spanned.starts_with('{') => join(&join(&table, &k), name),
        (Some(name), _) => name.to_string(),
        (None, _) if on_header => table,
        (None, Some(k)) => join(&table, &k),
        (None, None) => "-".to_string(),
    }
}

/// The bracket depth after `line`, given the depth before it; brackets inside strings and
/// comments do not count.
fn bracket_depth_after(line: &str, mut depth: usize) -> usize {
    let mut quote: Option<char> = None;
    let mut escaped = false;
    for c in line.chars() {
        match quote {
            Some('"') if escaped => escaped = false,
            Some('"') if c == '\\' => escaped = true,
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None => match c {
                '"' | '\'' => quote = Some(c),
                '#' => break,
                '[' => depth += 1,
                ']' => depth = depth.saturating_sub(1),
                _ => {}
            },
        }
    }
    depth
}
