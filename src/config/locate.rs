//! Finding where a key sits in the file, so that every error can name a
//! line. serde gives us byte spans for parse errors and nothing at all for
//! range checks done afterwards; an index of every key's span answers both.

use std::ops::Range;
use toml_edit::{Document, Item, Table, Value};

#[derive(Debug, Clone)]
struct Entry {
    path: String,
    key: Option<Range<usize>>,
    value: Option<Range<usize>>,
}

#[derive(Debug, Default)]
pub struct SpanIndex {
    entries: Vec<Entry>,
    line_starts: Vec<usize>,
}

impl SpanIndex {
    /// An index of `text`; empty (but still able to count lines) if the
    /// text is not valid TOML.
    pub fn new(text: &str) -> SpanIndex {
        let mut idx = SpanIndex {
            entries: Vec::new(),
            line_starts: std::iter::once(0)
                .chain(text.match_indices('\n').map(|(i, _)| i + 1))
                .collect(),
        };
        if let Ok(doc) = Document::parse(text) {
            walk_table("", &doc, &mut idx.entries);
        }
        idx
    }

    /// 1-based line of a byte offset.
    pub fn line_of(&self, offset: usize) -> usize {
        self.line_starts.partition_point(|&s| s <= offset)
    }

    /// The line of a dotted key (`controller.wait_s`, `alerts.webhook[0].url`).
    pub fn line_of_key(&self, path: &str) -> Option<usize> {
        let e = self.entries.iter().find(|e| e.path == path)?;
        let span = e.value.clone().or_else(|| e.key.clone())?;
        Some(self.line_of(span.start))
    }

    /// The source text of a key's value, as written.
    pub fn value_text<'t>(&self, path: &str, text: &'t str) -> Option<&'t str> {
        let e = self.entries.iter().find(|e| e.path == path)?;
        text.get(e.value.clone()?).map(str::trim)
    }

    /// The innermost key whose key or value covers `offset`.
    pub fn path_at(&self, offset: usize) -> Option<&str> {
        let covers = |r: &Option<Range<usize>>| {
            r.as_ref()
                .is_some_and(|r| r.start <= offset && offset < r.end.max(r.start + 1))
        };
        self.entries
            .iter()
            .filter(|e| covers(&e.key) || covers(&e.value))
            .max_by_key(|e| e.path.len())
            .map(|e| e.path.as_str())
    }
}

fn join(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_owned()
    } else {
        format!("{prefix}.{key}")
    }
}

fn walk_table(prefix: &str, table: &Table, out: &mut Vec<Entry>) {
    for (k, item) in table.iter() {
        let path = join(prefix, k);
        out.push(Entry {
            path: path.clone(),
            key: table.key(k).and_then(|k| k.span()),
            value: item.span(),
        });
        walk_item(&path, item, out);
    }
}

fn walk_item(path: &str, item: &Item, out: &mut Vec<Entry>) {
    match item {
        Item::None => {}
        Item::Table(t) => walk_table(path, t, out),
        Item::ArrayOfTables(a) => {
            for (i, t) in a.iter().enumerate() {
                let p = format!("{path}[{i}]");
                out.push(Entry {
                    path: p.clone(),
                    key: None,
                    value: t.span(),
                });
                walk_table(&p, t, out);
            }
        }
        Item::Value(v) => walk_value(path, v, out),
    }
}

fn walk_value(path: &str, value: &Value, out: &mut Vec<Entry>) {
    match value {
        Value::InlineTable(t) => {
            for (k, v) in t.iter() {
                let p = join(path, k);
                out.push(Entry {
                    path: p.clone(),
                    key: t.key(k).and_then(|k| k.span()),
                    value: v.span(),
                });
                walk_value(&p, v, out);
            }
        }
        Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                let p = format!("{path}[{i}]");
                out.push(Entry {
                    path: p.clone(),
                    key: None,
                    value: v.span(),
                });
                walk_value(&p, v, out);
            }
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "# top\n[controller]\nask_s = 2.5\nwait_s = -3\n\n[[alerts.webhook]]\nurl = \"http://a\"\nsecret = { env = \"X\" }\n";

    #[test]
    fn lines_of_keys_tables_and_inline_tables() {
        let idx = SpanIndex::new(TEXT);
        assert_eq!(idx.line_of_key("controller.ask_s"), Some(3));
        assert_eq!(idx.line_of_key("controller.wait_s"), Some(4));
        assert_eq!(idx.value_text("controller.wait_s", TEXT), Some("-3"));
        assert_eq!(idx.line_of_key("alerts.webhook[0].url"), Some(7));
        assert_eq!(idx.line_of_key("alerts.webhook[0].secret.env"), Some(8));
        assert_eq!(idx.line_of_key("controller.nope"), None);
    }

    #[test]
    fn path_at_finds_the_innermost_key() {
        let idx = SpanIndex::new(TEXT);
        let off = TEXT.find("wait_s").unwrap();
        assert_eq!(idx.path_at(off), Some("controller.wait_s"));
        let off = TEXT.find("env").unwrap();
        assert_eq!(idx.path_at(off), Some("alerts.webhook[0].secret.env"));
        assert_eq!(idx.line_of(0), 1);
        assert_eq!(idx.line_of(TEXT.find("[controller]").unwrap()), 2);
    }
}
