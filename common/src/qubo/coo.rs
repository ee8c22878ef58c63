//! dimod-compatible COO text files (`dimod.serialization.coo`) for QUBO models.
//!
//! Layout: a `# vartype=BINARY` header, `# variables=N` and `# offset=C` comments (dimod skips
//! comments, so a dimod user adds the offset by hand), then one `i j value` line per term with
//! `i <= j` (`i == i` is linear). Values are written in plain decimal notation with the shortest
//! digits that read back to the same `f64`: dimod's reader silently skips lines with an exponent,
//! so we never write one, and we refuse one on reading rather than losing the term.

use super::{Qubo, QuboBuilder};
use std::fmt::Write as _;
use std::path::Path;

/// Most variables a file may declare or index (4,194,304). A model costs about 16 bytes per
/// variable before any term (the linear vector and the CSR row index), so a 20-byte header such
/// as `# variables=N` or one line `N N 1` can make the reader allocate at most about 64 MiB; the
/// QUBOs qfleet builds or reads have thousands of variables.
pub const MAX_VARIABLES: usize = 1 << 22;

/// A COO file that could not be read, naming the file and, for content errors, the line.
#[derive(Debug, thiserror::Error)]
pub enum CooError {
    #[error("{file}: {source}")]
    Io { file: String, source: std::io::Error },
    #[error("{file}:{line}: {message}")]
    Parse { file: String, line: usize, message: String },
}

/// The COO text of `model`, ending with a newline.
pub fn to_string(model: &Qubo) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "# vartype=BINARY");
    let _ = writeln!(out, "# variables={}", model.num_vars());
    let _ = writeln!(out, "# offset={}", decimal(model.offset()));
    for i in 0..model.num_vars() {
        let h = model.linear()[i];
        if h != 0.0 {
            let _ = writeln!(out, "{i} {i} {}", decimal(h));
        }
        for (j, v) in model.neighbors(i).filter(|&(j, _)| j > i) {
            let _ = writeln!(out, "{i} {j} {}", decimal(v));
        }
    }
    out
}

/// Write `model` to `path` as COO text.
pub fn write(path: &Path, model: &Qubo) -> Result<(), CooError> {
    std::fs::write(path, to_string(model))
        .map_err(|source| CooError::Io { file: path.display().to_string(), source })
}

/// Read a COO file.
pub fn read(path: &Path) -> Result<Qubo, CooError> {
    let file = path.display().to_string();
    let text =
        crate::error::read_limited(path).map_err(|source| CooError::Io { file: file.clone(), source })?;
    parse(&text, &file)
}

/// Parse COO text; `file` names the source in error messages.
pub fn parse(text: &str, file: &str) -> Result<Qubo, CooError> {
    let err = |line: usize, message: String| CooError::Parse { file: file.to_string(), line, message };
    let mut builder = QuboBuilder::new(0);
    let mut declared: Option<usize> = None;
    for (k, raw) in text.lines().enumerate() {
        let line = k + 1;
        let content = raw.trim();
        if content.is_empty() {
            continue;
        }
        if let Some(comment) = content.strip_prefix('#') {
            match header(comment).map_err(|m| err(line, m))? {
                Header::Variables(n) => {
                    if builder.num_vars() > n {
                        return Err(err(
                            line,
                            format!("variables={n}, but index {} was already used", builder.num_vars() - 1),
                        ));
                    }
                    declared = Some(n);
                    if n > 0 {
                        builder.add_linear(n - 1, 0.0);
                    }
                }
                Header::Offset(c) => builder.add_offset(c),
                Header::Other => {}
            }
            continue;
        }
        let (i, j, v) = term(content, declared.unwrap_or(MAX_VARIABLES)).map_err(|m| err(line, m))?;
        builder.add_quadratic(i, j, v);
    }
    Ok(builder.build())
}

enum Header {
    Variables(usize),
    Offset(f64),
    Other,
}

/// A `#` comment: `vartype=` must be BINARY; `variables=` and `offset=` are ours; the rest is
/// free text.
fn header(comment: &str) -> Result<Header, String> {
    let body = comment.trim();
    let Some((key, value)) = body.split_once(['=', ':']) else { return Ok(Header::Other) };
    let value = value.trim();
    match key.trim() {
        "vartype" if value.eq_ignore_ascii_case("BINARY") => Ok(Header::Other),
        "vartype" => Err(format!("vartype is {value:?}, only BINARY (0/1) models are supported")),
        "variables" => value
            .parse::<usize>()
            .ok()
            .filter(|n| *n <= MAX_VARIABLES)
            .map(Header::Variables)
            .ok_or_else(|| format!("variables must be a count up to {MAX_VARIABLES}, got {value:?}")),
        "offset" => number(value).map(Header::Offset).map_err(|m| format!("offset: {m}")),
        _ => Ok(Header::Other),
    }
}

/// One `i j value` line; indices must be below `limit`.
fn term(content: &str, limit: usize) -> Result<(usize, usize, f64), String> {
    let fields: Vec<&str> = content.split_whitespace().collect();
    let [i, j, v] = fields[..] else {
        return Err(format!("expected `i j value`, got {} fields in {content:?}", fields.len()));
    };
    let i = index(i, limit)?;
    let j = index(j, limit)?;
    let v = number(v)?;
    Ok((i, j, v))
}

fn index(text: &str, limit: usize) -> Result<usize, String> {
    if text.is_empty() || !text.bytes().all(|b| b.is_ascii_digit()) {
        return Err(format!("variable index {text:?} is not a non-negative integer"));
    }
    match text.parse::<usize>() {
        Ok(i) if i < limit => Ok(i),
        _ => Err(format!("variable index {text} is out of range (must be below {limit})")),
    }
}

/// A finite decimal number without exponent, as dimod reads it: `[+-]?digits[.digits]`.
fn number(text: &str) -> Result<f64, String> {
    let unsigned = text.strip_prefix(['+', '-']).unwrap_or(text);
    let (int, frac) = unsigned.split_once('.').unwrap_or((unsigned, "0"));
    let digits = |s: &str| s.bytes().all(|b| b.is_ascii_digit());
    let lower = text.to_ascii_lowercase();
    if lower.contains("nan") || lower.contains("inf") {
        return Err(format!("value {text:?} is not finite"));
    }
    if lower.contains('e') && !lower.contains("nan") {
        return Err(format!(
            "value {text:?} uses exponent notation, which COO readers skip; write it in plain decimal"
        ));
    }
    if (int.is_empty() && frac.is_empty()) || frac.is_empty() || !digits(int) || !digits(frac) {
        return Err(format!("value {text:?} is not a decimal number"));
    }
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(format!("value {text:?} is not a finite number")),
    }
}

/// Shortest plain-decimal text that parses back to exactly `v` (Rust never uses an exponent
/// in `Display` for floats).
fn decimal(v: f64) -> String {
    if v == 0.0 { "0".to_string() } else { format!("{v}") }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_follow_the_dimod_grammar() {
        assert_eq!(number("-1.5"), Ok(-1.5));
        assert_eq!(number("+.25"), Ok(0.25));
        assert_eq!(number("3"), Ok(3.0));
        assert!(number("1e5").is_err());
        assert!(number("NaN").is_err());
        assert!(number("-inf").is_err());
        assert!(number("1.").is_err());
        assert!(number("").is_err());
        assert!(number("0x10").is_err());
    }

    #[test]
    fn decimals_never_use_an_exponent() {
        for v in [1e-300, 1e300, 0.1 + 0.2, -7.0, 123456.789e-12] {
            let s = decimal(v);
            assert!(!s.contains('e'), "{s}");
            assert_eq!(s.parse::<f64>(), Ok(v));
        }
    }
}
