//! A small XML element tree on top of quick-xml, for the VOC and CVAT readers.
//!
//! [`parse_xml`] turns a document into an [`Element`] tree (names, attributes,
//! text, children, byte offset of each start tag) or a [`DataError::Syntax`]
//! with line and column. Nesting deeper than [`MAX_DEPTH`] is refused so that
//! hostile input cannot exhaust the stack. Namespaces, DTDs and custom
//! entities are not supported; the label formats do not use them.

use std::path::Path;

use quick_xml::escape::resolve_predefined_entity;
use quick_xml::events::{BytesStart, Event};
use quick_xml::{Reader, XmlVersion};

use crate::error::DataError;

/// Deepest element nesting accepted.
pub(crate) const MAX_DEPTH: usize = 64;

/// One element of a parsed document.
#[derive(Debug, Clone, Default)]
pub(crate) struct Element {
    pub name: String,
    pub attrs: Vec<(String, String)>,
    pub children: Vec<Element>,
    /// Concatenated text content, untrimmed.
    pub text: String,
    /// Byte offset of the start tag in the document.
    pub offset: usize,
}

impl Element {
    /// The first child called `name`.
    pub fn child(&self, name: &str) -> Option<&Element> {
        self.children.iter().find(|c| c.name == name)
    }

    /// All children called `name`, in document order.
    pub fn children_named<'a>(&'a self, name: &'a str) -> impl Iterator<Item = &'a Element> + 'a {
        self.children.iter().filter(move |c| c.name == name)
    }

    /// The value of attribute `name`.
    pub fn attr(&self, name: &str) -> Option<&str> {
        self.attrs
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
    }

    /// The trimmed text of the first child called `name`.
    pub fn child_text(&self, name: &str) -> Option<&str> {
        self.child(name).map(|c| c.text.trim())
    }
}

/// 1-based line and column of byte `offset` in `text` (column counts characters).
pub(crate) fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let mut end = offset.min(text.len());
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let before = &text[..end];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before[line_start..].chars().count() + 1;
    (line, column)
}

/// A [`DataError::Syntax`] at byte `offset` of `text`.
pub(crate) fn syntax_at(path: &Path, text: &str, offset: usize, message: String) -> DataError {
    let (line, column) = line_col(text, offset);
    DataError::Syntax {
        path: path.to_path_buf(),
        line,
        column,
        message,
    }
}

fn start_element(
    e: &BytesStart<'_>,
    offset: usize,
    path: &Path,
    text: &str,
) -> Result<Element, DataError> {
    let mut el = Element {
        name: e.name().0.to_string(),
        offset,
        ..Default::default()
    };
    for a in e.attributes() {
        let a = a.map_err(|err| syntax_at(path, text, offset, format!("bad attribute: {err}")))?;
        let value = a
            .normalized_value(XmlVersion::Implicit1_0)
            .map_err(|err| syntax_at(path, text, offset, format!("bad attribute value: {err}")))?;
        el.attrs.push((a.key.0.to_string(), value.into_owned()));
    }
    Ok(el)
}

/// Parses a whole document into its root element.
///
/// # Errors
/// [`DataError::Syntax`] with line and column for malformed XML, a missing or
/// second root element, text outside the root, unknown entities or nesting
/// deeper than [`MAX_DEPTH`].
pub(crate) fn parse_xml(text: &str, path: &Path) -> Result<Element, DataError> {
    let mut reader = Reader::from_str(text);
    let mut stack: Vec<Element> = Vec::new();
    let mut root: Option<Element> = None;
    loop {
        let pos = usize::try_from(reader.buffer_position()).unwrap_or(usize::MAX);
        let ev = reader.read_event().map_err(|e| {
            let at = usize::try_from(reader.error_position()).unwrap_or(pos);
            syntax_at(path, text, at, format!("malformed XML: {e}"))
        })?;
        match ev {
            Event::Start(e) | Event::Empty(e) if root.is_some() && stack.is_empty() => {
                let name = e.name().0.to_string();
                return Err(syntax_at(
                    path,
                    text,
                    pos,
                    format!("second root element <{name}>"),
                ));
            }
            Event::Start(e) => {
                if stack.len() >= MAX_DEPTH {
                    return Err(syntax_at(
                        path,
                        text,
                        pos,
                        format!("elements nested deeper than {MAX_DEPTH}"),
                    ));
                }
                stack.push(start_element(&e, pos, path, text)?);
            }
            Event::Empty(e) => {
                let el = start_element(&e, pos, path, text)?;
                match stack.last_mut() {
                    Some(parent) => parent.children.push(el),
                    None => root = Some(el),
                }
            }
            Event::End(_) => {
                // quick-xml checks that end names match their start tags.
                let Some(el) = stack.pop() else {
                    return Err(syntax_at(path, text, pos, "unexpected end tag".into()));
                };
                match stack.last_mut() {
                    Some(parent) => parent.children.push(el),
                    None => root = Some(el),
                }
            }
            Event::Text(t) => {
                let s = t.xml10_content();
                push_text(&mut stack, &s, path, text, pos)?;
            }
            Event::CData(t) => {
                let s = t.xml10_content();
                push_text(&mut stack, &s, path, text, pos)?;
            }
            Event::GeneralRef(r) => {
                let resolved: String = match r.resolve_char_ref() {
                    Ok(Some(c)) => c.to_string(),
                    Ok(None) => match resolve_predefined_entity(&r) {
                        Some(s) => s.to_string(),
                        None => {
                            return Err(syntax_at(
                                path,
                                text,
                                pos,
                                format!("unknown entity &{};", &*r),
                            ))
                        }
                    },
                    Err(e) => {
                        return Err(syntax_at(
                            path,
                            text,
                            pos,
                            format!("bad character reference: {e}"),
                        ))
                    }
                };
                push_text(&mut stack, &resolved, path, text, pos)?;
            }
            Event::Comment(_) | Event::Decl(_) | Event::PI(_) | Event::DocType(_) => {}
            Event::Eof => break,
        }
    }
    if let Some(open) = stack.last() {
        return Err(syntax_at(
            path,
            text,
            text.len(),
            format!("element <{}> is never closed", open.name),
        ));
    }
    root.ok_or_else(|| syntax_at(path, text, 0, "no root element".into()))
}

fn push_text(
    stack: &mut [Element],
    s: &str,
    path: &Path,
    text: &str,
    pos: usize,
) -> Result<(), DataError> {
    match stack.last_mut() {
        Some(el) => {
            el.text.push_str(s);
            Ok(())
        }
        None if s.trim().is_empty() => Ok(()),
        None => Err(syntax_at(
            path,
            text,
            pos,
            "text outside the root element".into(),
        )),
    }
}

/// Escapes `s` for use in XML text or a double-quoted attribute.
pub(crate) fn esc(s: &str) -> std::borrow::Cow<'_, str> {
    quick_xml::escape::escape(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_a_small_tree() {
        let doc = "<?xml version=\"1.0\"?>\n<a x=\"1 &amp; 2\"><b>hi &lt;there&gt;</b><c/><!-- no --></a>";
        let root = parse_xml(doc, Path::new("t.xml")).unwrap();
        assert_eq!(root.name, "a");
        assert_eq!(root.attr("x"), Some("1 & 2"));
        assert_eq!(root.child_text("b"), Some("hi <there>"));
        assert!(root.child("c").is_some());
        assert_eq!(line_col(doc, root.offset), (2, 1));
    }

    #[test]
    fn errors_give_line_and_column() {
        let doc = "<a>\n  <b>\n</a>";
        match parse_xml(doc, Path::new("t.xml")).unwrap_err() {
            DataError::Syntax { line, .. } => assert_eq!(line, 3),
            e => panic!("{e}"),
        }
        assert!(parse_xml("<a>", Path::new("t.xml")).is_err());
        assert!(parse_xml("", Path::new("t.xml")).is_err());
        assert!(parse_xml("<a/><b/>", Path::new("t.xml")).is_err());
        assert!(parse_xml("<a>&foo;</a>", Path::new("t.xml")).is_err());
        let deep = "<a>".repeat(MAX_DEPTH + 1);
        assert!(parse_xml(&deep, Path::new("t.xml")).is_err());
    }
}
