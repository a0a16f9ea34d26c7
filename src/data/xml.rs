//! The XML helpers every JAAD reader shares: reading a file, parsing it
//! with a bounded depth, and attributes with their line in the error.

use std::path::Path;

use crate::error::{Error, Result};
use crate::io::limits::MAX_XML_DEPTH;

/// The text of an XML file, as UTF-8.
pub(crate) fn read_xml(path: &Path) -> Result<String> {
    crate::io::read_text(path)
}

/// The deepest element nesting of `text`, counted without parsing, so that a
/// hostile file cannot overflow the stack of the recursive XML parser. It
/// never undercounts: comments, declarations and quoted `>` are skipped.
fn xml_depth(text: &str) -> usize {
    let b = text.as_bytes();
    let (mut depth, mut deepest, mut i) = (0usize, 0usize, 0usize);
    while let Some(off) = b[i..].iter().position(|&c| c == b'<') {
        i += off + 1;
        match b.get(i) {
            Some(b'/') => depth = depth.saturating_sub(1),
            Some(b'?') | Some(b'!') => {}
            _ => {
                // Find the tag's end outside quotes; `/>` closes it at once.
                let mut quote = None;
                let mut j = i;
                while j < b.len() {
                    match (quote, b[j]) {
                        (None, b'"') | (None, b'\'') => quote = Some(b[j]),
                        (Some(q), c) if c == q => quote = None,
                        (None, b'>') => break,
                        _ => {}
                    }
                    j += 1;
                }
                if j == 0 || b.get(j - 1) != Some(&b'/') {
                    depth += 1;
                    deepest = deepest.max(depth);
                }
                i = j;
            }
        }
    }
    deepest
}

pub(crate) fn parse<'a>(path: &Path, text: &'a str) -> Result<roxmltree::Document<'a>> {
    let depth = xml_depth(text);
    if depth > MAX_XML_DEPTH {
        return Err(Error::data(
            path,
            format!(
                "elements nest {depth} deep, over the limit of {MAX_XML_DEPTH} (docs/LIMITS.md)"
            ),
        ));
    }
    roxmltree::Document::parse(text).map_err(|e| Error::data(path, format!("malformed XML: {e}")))
}

/// Where in the file a node starts, as "line L" (JAAD files are often one line).
pub(crate) fn at(doc: &roxmltree::Document, node: roxmltree::Node) -> String {
    let p = doc.text_pos_at(node.range().start);
    format!("line {}, column {}", p.row, p.col)
}

pub(crate) fn attr<T: std::str::FromStr>(
    path: &Path,
    doc: &roxmltree::Document,
    node: roxmltree::Node,
    name: &str,
) -> Result<T> {
    let raw = node.attribute(name).ok_or_else(|| {
        Error::data(
            path,
            format!(
                "<{}> at {} has no `{name}`",
                node.tag_name().name(),
                at(doc, node)
            ),
        )
    })?;
    number(raw).map_err(|why| {
        Error::data(
            path,
            format!(
                "<{}> at {}: `{name}` = `{raw}` {why}",
                node.tag_name().name(),
                at(doc, node)
            ),
        )
    })
}

/// Parses a number, saying whether it is no number or one out of range.
pub(crate) fn number<T: std::str::FromStr>(raw: &str) -> std::result::Result<T, String> {
    let raw = raw.trim();
    raw.parse().map_err(|_| match raw.parse::<f64>() {
        Ok(v) if v.is_finite() => format!("is out of range for a {}", std::any::type_name::<T>()),
        _ => "is not a number".to_string(),
    })
}
