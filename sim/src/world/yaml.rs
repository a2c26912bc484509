//! The YAML that ROS map_server files use: one flat mapping of scalars, with `origin` a
//! sequence (flow `[x, y, yaw]` or block `- x` lines). Parsed here rather than with a YAML
//! crate: `serde_yaml` is deprecated and archived, `serde_yml` is archived with RustSec
//! advisories (RUSTSEC-2025-0067/0068), `serde_norway` is a hard fork whose maintainer
//! does not commit to the long term, and `yaml-rust2` is in maintenance mode pointing to
//! `saphyr`. For a format of seven flat keys, fifty lines with line-numbered errors beat a
//! dependency; anything outside this subset is rejected with its line, never misread.

use std::collections::BTreeMap;

/// A value: a scalar (quotes removed) or a sequence of scalars.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Value {
    Scalar(String),
    List(Vec<String>),
}

/// A parsed key: its value and the 1-based line it is on.
pub(crate) type Document = BTreeMap<String, (Value, usize)>;

/// A syntax error at a 1-based line.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct YamlError {
    pub line: usize,
    pub what: String,
}

fn err(line: usize, what: impl Into<String>) -> YamlError {
    YamlError {
        line,
        what: what.into(),
    }
}

/// Removes a trailing `# comment` that is outside quotes.
fn strip_comment(line: &str) -> &str {
    let mut quote = None;
    for (i, ch) in line.char_indices() {
        match (quote, ch) {
            (None, '\'' | '"') => quote = Some(ch),
            (Some(q), c) if c == q => quote = None,
            (None, '#') if i == 0 || line[..i].ends_with([' ', '\t']) => return &line[..i],
            _ => {}
        }
    }
    line
}

fn scalar(text: &str, line: usize) -> Result<String, YamlError> {
    let t = text.trim();
    for q in ['"', '\''] {
        if let Some(rest) = t.strip_prefix(q) {
            return rest
                .strip_suffix(q)
                .map(str::to_owned)
                .ok_or_else(|| err(line, format!("unterminated {q}quoted string")));
        }
    }
    if t.starts_with(['{', '&', '*', '!', '|', '>']) {
        return Err(err(line, format!("unsupported YAML value `{t}`")));
    }
    Ok(t.to_owned())
}

/// Parses the map_server subset of YAML.
pub(crate) fn parse(text: &str) -> Result<Document, YamlError> {
    let mut doc = Document::new();
    // The key whose block sequence is being read, if any.
    let mut open_list: Option<(String, usize, Vec<String>)> = None;
    for (i, raw) in text.lines().enumerate() {
        let n = i + 1;
        let line = strip_comment(raw).trim_end();
        if line.trim().is_empty() || (line == "---" && doc.is_empty()) {
            continue;
        }
        if line.starts_with([' ', '\t']) {
            let item = line.trim_start();
            let Some(value) = item
                .strip_prefix("- ")
                .or_else(|| (item == "-").then_some(""))
            else {
                return Err(err(
                    n,
                    "nested mappings are not part of the map_server format",
                ));
            };
            let Some((_, _, items)) = open_list.as_mut() else {
                return Err(err(n, "indented line outside a sequence"));
            };
            items.push(scalar(value, n)?);
            continue;
        }
        if let Some((key, at, items)) = open_list.take() {
            doc.insert(key, (Value::List(items), at));
        }
        let Some((key, value)) = line.split_once(':') else {
            return Err(err(n, format!("expected `key: value`, got `{line}`")));
        };
        let key = scalar(key, n)?;
        if key.is_empty() {
            return Err(err(n, "empty key"));
        }
        if doc.contains_key(&key) || open_list.as_ref().is_some_and(|(k, _, _)| *k == key) {
            return Err(err(n, format!("duplicate key `{key}`")));
        }
        let value = value.trim();
        if value.is_empty() {
            open_list = Some((key, n, Vec::new()));
        } else if let Some(inner) = value.strip_prefix('[') {
            let Some(inner) = inner.strip_suffix(']') else {
                return Err(err(n, format!("`{key}`: unterminated `[` sequence")));
            };
            let items = if inner.trim().is_empty() {
                Vec::new()
            } else {
                inner
                    .split(',')
                    .map(|s| scalar(s, n))
                    .collect::<Result<_, _>>()?
            };
            doc.insert(key, (Value::List(items), n));
        } else {
            doc.insert(key, (Value::Scalar(scalar(value, n)?), n));
        }
    }
    if let Some((key, at, items)) = open_list {
        doc.insert(key, (Value::List(items), at));
    }
    Ok(doc)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn parses_the_map_server_subset() {
        let doc = parse(
            "---\n# map\nimage: \"my map.pgm\"  # comment\nresolution: 0.05\norigin: [-10.0, -5, 0.0]\nnegate: 0\nextra:\n  - 1\n  - 'two'\n",
        )
        .unwrap();
        assert_eq!(doc["image"], (Value::Scalar("my map.pgm".into()), 3));
        assert_eq!(doc["resolution"].0, Value::Scalar("0.05".into()));
        assert_eq!(
            doc["origin"].0,
            Value::List(vec!["-10.0".into(), "-5".into(), "0.0".into()])
        );
        assert_eq!(
            doc["extra"],
            (Value::List(vec!["1".into(), "two".into()]), 7)
        );
    }

    #[test]
    fn rejects_what_it_does_not_understand_with_the_line() {
        assert_eq!(parse("a: 1\na: 2\n").unwrap_err().line, 2);
        assert_eq!(parse("a: 1\nnot yaml\n").unwrap_err().line, 2);
        assert_eq!(parse("a:\n  b: 1\n").unwrap_err().line, 2);
        assert_eq!(parse("a: [1, 2\n").unwrap_err().line, 1);
        assert_eq!(parse("a: \"x\n").unwrap_err().line, 1);
        assert_eq!(parse("a: {b: 1}\n").unwrap_err().line, 1);
    }
}
