//! Small helpers to walk a parsed TOML table with exact errors, shared by presets and scenarios.

use crate::error::{EnvError, Result};

/// Parses `text` as a TOML document; syntax errors name the origin, line and column.
pub(crate) fn parse_toml(text: &str, origin: &str) -> Result<toml::Table> {
    text.parse::<toml::Table>().map_err(|e| {
        let message = match e.span() {
            Some(span) => {
                let before = &text[..span.start.min(text.len())];
                let line = before.matches('\n').count() + 1;
                let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
                format!("line {line}, column {column}: {}", e.message().trim())
            }
            None => e.message().trim().to_owned(),
        };
        EnvError::Syntax {
            origin: origin.to_owned(),
            message,
        }
    })
}

/// A number for messages: 12 significant digits at most (hides binary noise such as
/// 0.038099999999999995), exponent form outside [1e-3, 1e7).
pub(crate) fn fmt_num(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let rounded: f64 = format!("{x:.11e}").parse().unwrap_or(x);
    if (1e-3..1e7).contains(&rounded.abs()) {
        format!("{rounded}")
    } else {
        format!("{rounded:e}")
    }
}

/// `prefix.key`, or `key` for an empty prefix.
pub(crate) fn join(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_owned()
    } else {
        format!("{prefix}.{key}")
    }
}

/// The value as it would be written in the file (for messages).
pub(crate) fn show(value: &toml::Value) -> String {
    match value {
        toml::Value::Float(x) => fmt_num(*x),
        other => other.to_string(),
    }
}

/// ", did you mean `x`?" for the closest candidate, or "" when none is close.
///
/// A key that is a candidate plus a suffix (`piston_diameter_m` for `piston_diameter`), or the
/// start of exactly one candidate (`dead_zone` for `dead_zone_start`), is matched first; otherwise the smallest edit distance (with transpositions) within
/// max(2, len/3).
pub(crate) fn did_you_mean<'a>(key: &str, candidates: impl IntoIterator<Item = &'a str>) -> String {
    let candidates: Vec<&str> = candidates.into_iter().collect();
    if let Some(c) = candidates
        .iter()
        .filter(|c| key.len() > c.len() && key.starts_with(**c) && key[c.len()..].starts_with('_'))
        .max_by_key(|c| c.len())
    {
        return format!(", did you mean `{c}`?");
    }
    let longer: Vec<&&str> = candidates
        .iter()
        .filter(|c| c.starts_with(&format!("{key}_")))
        .collect();
    if let [c] = longer[..] {
        return format!(", did you mean `{c}`?");
    }
    let best = candidates
        .iter()
        .map(|c| (edit_distance(key, c), *c))
        .min_by_key(|(d, _)| *d);
    match best {
        Some((d, c)) if d <= 2.max(key.chars().count() / 3) => format!(", did you mean `{c}`?"),
        _ => String::new(),
    }
}

/// Optimal-string-alignment distance: insertions, deletions, substitutions and adjacent
/// transpositions each cost 1.
fn edit_distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.chars().collect();
    let b: Vec<char> = b.chars().collect();
    let mut d = vec![vec![0usize; b.len() + 1]; a.len() + 1];
    for (i, row) in d.iter_mut().enumerate() {
        row[0] = i;
    }
    for (j, cell) in d[0].iter_mut().enumerate() {
        *cell = j;
    }
    for i in 1..=a.len() {
        for j in 1..=b.len() {
            let cost = usize::from(a[i - 1] != b[j - 1]);
            d[i][j] = (d[i - 1][j] + 1).min(d[i][j - 1] + 1).min(d[i - 1][j - 1] + cost);
            if i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1] {
                d[i][j] = d[i][j].min(d[i - 2][j - 2] + 1);
            }
        }
    }
    d[a.len()][b.len()]
}

/// Rejects the first key of `table` not in `allowed`, naming it `prefix.key`.
pub(crate) fn check_keys(table: &toml::Table, allowed: &[&str], origin: &str, prefix: &str) -> Result<()> {
    for key in table.keys() {
        if !allowed.contains(&key.as_str()) {
            return Err(EnvError::UnknownField {
                origin: origin.to_owned(),
                field: join(prefix, key),
                hint: did_you_mean(key, allowed.iter().copied()),
            });
        }
    }
    Ok(())
}

/// The value of a required key.
pub(crate) fn require<'a>(table: &'a toml::Table, key: &str, origin: &str, prefix: &str) -> Result<&'a toml::Value> {
    table.get(key).ok_or_else(|| EnvError::MissingField {
        origin: origin.to_owned(),
        field: join(prefix, key),
    })
}

/// An "expected a …" error for a value of the wrong TOML type.
pub(crate) fn wrong_type(value: &toml::Value, expected: &str, origin: &str, field: &str) -> EnvError {
    EnvError::InvalidValue {
        origin: origin.to_owned(),
        field: field.to_owned(),
        value: show(value),
        reason: format!("expected {expected}, found {}", article(value.type_str())),
    }
}

/// "a string", "an integer".
fn article(noun: &str) -> String {
    let an = noun.starts_with(['a', 'e', 'i', 'o', 'u']);
    format!("{} {noun}", if an { "an" } else { "a" })
}

/// A finite number (TOML integer or float; TOML allows `inf` and `nan`, physics does not).
pub(crate) fn number(value: &toml::Value, origin: &str, field: &str) -> Result<f64> {
    let x = match value {
        toml::Value::Integer(i) => *i as f64,
        toml::Value::Float(x) => *x,
        other => return Err(wrong_type(other, "a number", origin, field)),
    };
    if x.is_finite() {
        Ok(x)
    } else {
        Err(EnvError::InvalidValue {
            origin: origin.to_owned(),
            field: field.to_owned(),
            value: show(value),
            reason: "must be finite".to_owned(),
        })
    }
}

/// A whole, non-negative number written as a TOML integer.
pub(crate) fn whole(value: &toml::Value, origin: &str, field: &str) -> Result<u64> {
    match value {
        toml::Value::Integer(i) if *i >= 0 => Ok(*i as u64),
        toml::Value::Integer(_) => Err(EnvError::InvalidValue {
            origin: origin.to_owned(),
            field: field.to_owned(),
            value: show(value),
            reason: "a count cannot be negative".to_owned(),
        }),
        other => Err(wrong_type(
            other,
            "a whole number (TOML integer, e.g. `1`)",
            origin,
            field,
        )),
    }
}

/// A string.
pub(crate) fn string<'a>(value: &'a toml::Value, origin: &str, field: &str) -> Result<&'a str> {
    value
        .as_str()
        .ok_or_else(|| wrong_type(value, "a string", origin, field))
}

/// A table.
pub(crate) fn table<'a>(value: &'a toml::Value, origin: &str, field: &str) -> Result<&'a toml::Table> {
    value
        .as_table()
        .ok_or_else(|| wrong_type(value, "a table", origin, field))
}

/// The first non-finite float anywhere inside `value`, with its dotted path.
pub(crate) fn first_non_finite(value: &toml::Value, path: &str) -> Option<(String, f64)> {
    match value {
        toml::Value::Float(x) if !x.is_finite() => Some((path.to_owned(), *x)),
        toml::Value::Array(items) => items
            .iter()
            .enumerate()
            .find_map(|(k, v)| first_non_finite(v, &format!("{path}[{k}]"))),
        toml::Value::Table(t) => t.iter().find_map(|(k, v)| first_non_finite(v, &join(path, k))),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hints_catch_unit_suffixes_typos_and_transpositions() {
        let fields = ["piston_diameter", "rod_diameter", "stroke"];
        assert_eq!(
            did_you_mean("piston_diameter_m", fields),
            ", did you mean `piston_diameter`?"
        );
        assert_eq!(
            did_you_mean("piston_diamter", fields),
            ", did you mean `piston_diameter`?"
        );
        assert_eq!(did_you_mean("stoke", fields), ", did you mean `stroke`?");
        assert_eq!(did_you_mean("piston", fields), ", did you mean `piston_diameter`?");
        assert_eq!(
            did_you_mean("unti", ["value", "unit", "source"]),
            ", did you mean `unit`?"
        );
        assert_eq!(did_you_mean("colour", fields), "");
    }

    #[test]
    fn numbers_print_without_binary_noise() {
        assert_eq!(fmt_num(1.5 * 0.0254), "0.0381");
        assert_eq!(fmt_num(9.5e-12), "9.5e-12");
        assert_eq!(fmt_num(6.89e8), "6.89e8");
        assert_eq!(fmt_num(-5.0), "-5");
        assert_eq!(fmt_num(f64::INFINITY), "inf");
    }

    #[test]
    fn syntax_errors_give_line_and_column() {
        let err = parse_toml("a = 1\nb = = 2\n", "x.toml").unwrap_err().to_string();
        assert!(err.starts_with("x.toml: not valid TOML: line 2"), "{err}");
    }
}
