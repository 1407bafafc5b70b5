//! The YAML subset that camera calibration files are written in, read strictly.
//!
//! Two producers matter: Kalibr (PyYAML's block style: `cam0:` maps by indentation, 4x4
//! matrices as block lists of flow lists `- [a, b, c, d]`, long flow lists wrapped over
//! several lines) and EuRoC ASL's `sensor.yaml` (OpenCV's `FileStorage` style, starting with
//! the directive `%YAML:1.0`, which is not valid YAML 1.2, and a matrix as the map
//! `{rows, cols, data: [...]}` written in block style). This reader accepts exactly what they
//! write, and nothing is guessed:
//!
//! * maps by indentation (`key: value`, or `key:` with the value on the following, more
//!   indented lines; a block list may sit at the key's own indentation, as PyYAML writes it);
//! * block lists (`- item`), whose items are scalars or flow lists;
//! * flow lists `[a, b, …]`, nested or not, possibly over several lines;
//! * plain and quoted (`'…'`, `"…"`, no escapes) scalars;
//! * `#` comments (at the start of a line, or after a blank), blank lines, a leading `%…`
//!   directive and `---` document marker.
//!
//! Anything else (flow maps `{…}`, anchors, multi-document files, tabs in indentation, a key
//! twice in one map) is an error naming file and line. A YAML crate is not used: the
//! maintained choices reject OpenCV's header, and serde_yaml is unmaintained.
//!
//! Values keep their 1-based line, so the typed accessors ([`YamlFile::f64`],
//! [`YamlFile::f64_list`], …) name the line of a value that is missing, not a number, or a
//! list of the wrong length.

use crate::error::{DataError, Result};
use std::path::{Path, PathBuf};

/// A flow map's opening brace (this reader rejects flow maps). Named, so brace-matching tools
/// that read the source as text are not misled by a brace in a character literal.
const FLOW_MAP_OPEN: u8 = 0x7b;

/// One parsed value and the line it starts on.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Node {
    pub line: usize,
    pub value: Value,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Value {
    /// `key:` with nothing after or below it.
    Null,
    Scalar(String),
    List(Vec<Node>),
    /// Entries in file order; keys are unique.
    Map(Vec<(String, Node)>),
}

/// A parsed file: its path (for errors) and its root value (a map, at line 0: errors about
/// the top level name the file, not a line).
#[derive(Debug, Clone)]
pub(crate) struct YamlFile {
    pub path: PathBuf,
    pub root: Node,
}

/// One logical line: flow lists that continue on the following lines are joined into it.
/// `segments` maps byte offsets of `text` back to the physical lines they came from.
struct Logical {
    line: usize,
    indent: usize,
    text: String,
    segments: Vec<(usize, usize)>,
}

impl Logical {
    /// The physical line of byte offset `at` of `text`.
    fn line_at(&self, at: usize) -> usize {
        self.segments
            .iter()
            .rev()
            .find(|(off, _)| *off <= at)
            .map_or(self.line, |(_, l)| *l)
    }
}

impl YamlFile {
    /// Reads and parses `path`.
    pub fn read(path: &Path) -> Result<YamlFile> {
        let file = super::TextFile::read(path)?;
        Self::parse(path, &file.text)
    }

    /// Parses `text` (`path` names it in errors).
    pub fn parse(path: &Path, text: &str) -> Result<YamlFile> {
        let mut p = Parser {
            path: path.to_path_buf(),
            lines: Vec::new(),
            at: 0,
        };
        p.lex(text)?;
        let root = match p.lines.first() {
            None => Node {
                line: 0,
                value: Value::Map(Vec::new()),
            },
            Some(first) => {
                if first.indent != 0 {
                    return Err(p.error(first.line, "the first key must not be indented"));
                }
                let root = p.block(0)?;
                if let Some(l) = p.lines.get(p.at) {
                    return Err(p.error(
                        l.line,
                        "unexpected indentation (less than the block it follows, more than the one before)",
                    ));
                }
                root
            }
        };
        if !matches!(root.value, Value::Map(_)) {
            return Err(p.error(
                root.line,
                "the top level must be a map of `key: value` lines",
            ));
        }
        // The whole file is no line: a key missing at the top level names the file only.
        Ok(YamlFile {
            path: path.to_path_buf(),
            root: Node { line: 0, ..root },
        })
    }

    pub fn error(&self, line: usize, message: impl Into<String>) -> DataError {
        if line == 0 {
            DataError::Layout {
                path: self.path.clone(),
                message: message.into(),
            }
        } else {
            DataError::Parse {
                path: self.path.clone(),
                line,
                message: message.into(),
            }
        }
    }

    /// The value of `key` in the map `node`, if there is one.
    pub fn get<'a>(&self, node: &'a Node, key: &str) -> Option<&'a Node> {
        match &node.value {
            Value::Map(entries) => entries.iter().find(|(k, _)| k == key).map(|(_, v)| v),
            _ => None,
        }
    }

    /// The value of `key` in the map `node`; an error at the map's line when it is missing
    /// (`what` names the map, e.g. "cam0").
    pub fn require<'a>(&self, node: &'a Node, key: &str, what: &str) -> Result<&'a Node> {
        if !matches!(node.value, Value::Map(_)) {
            return Err(self.error(
                node.line,
                format!("{what} must be a map of `key: value` lines"),
            ));
        }
        self.get(node, key).ok_or_else(|| {
            self.error(
                node.line,
                format!("{what} has no `{key}:` (a required key is missing)"),
            )
        })
    }

    /// A scalar as text (`what` names it in errors).
    pub fn str<'a>(&self, node: &'a Node, what: &str) -> Result<&'a str> {
        match &node.value {
            Value::Scalar(s) => Ok(s),
            other => Err(self.error(
                node.line,
                format!("{what} must be a single value, found {}", describe(other)),
            )),
        }
    }

    /// A finite number.
    pub fn f64(&self, node: &Node, what: &str) -> Result<f64> {
        let s = self.str(node, what)?;
        match s.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(v) => Err(self.error(node.line, format!("{what}: {v} is not a finite number"))),
            Err(_) => Err(self.error(
                node.line,
                format!("{what}: `{}` is not a number", super::shorten(s)),
            )),
        }
    }

    /// A non-negative integer.
    pub fn usize(&self, node: &Node, what: &str) -> Result<usize> {
        let s = self.str(node, what)?;
        s.parse::<usize>().map_err(|_| {
            self.error(
                node.line,
                format!(
                    "{what}: `{}` is not a non-negative integer",
                    super::shorten(s)
                ),
            )
        })
    }

    /// A list of finite numbers; with `len`, exactly that many.
    pub fn f64_list(&self, node: &Node, what: &str, len: Option<usize>) -> Result<Vec<f64>> {
        let items = match &node.value {
            Value::List(items) => items,
            other => {
                return Err(self.error(
                    node.line,
                    format!("{what} must be a list `[…]`, found {}", describe(other)),
                ));
            }
        };
        if let Some(n) = len
            && items.len() != n
        {
            return Err(self.error(
                node.line,
                format!("{what} must have {n} numbers, found {}", items.len()),
            ));
        }
        items
            .iter()
            .enumerate()
            .map(|(i, x)| self.f64(x, &format!("{what}[{i}]")))
            .collect()
    }

    /// The items of a list.
    pub fn list<'a>(&self, node: &'a Node, what: &str) -> Result<&'a [Node]> {
        match &node.value {
            Value::List(items) => Ok(items),
            other => Err(self.error(
                node.line,
                format!("{what} must be a list, found {}", describe(other)),
            )),
        }
    }
}

fn describe(v: &Value) -> &'static str {
    match v {
        Value::Null => "nothing",
        Value::Scalar(_) => "a single value",
        Value::List(_) => "a list",
        Value::Map(_) => "a map",
    }
}

struct Parser {
    path: PathBuf,
    lines: Vec<Logical>,
    at: usize,
}

impl Parser {
    fn error(&self, line: usize, message: impl Into<String>) -> DataError {
        DataError::Parse {
            path: self.path.clone(),
            line,
            message: message.into(),
        }
    }

    /// Splits the text into logical lines: comments and blank lines dropped, flow lists that
    /// are still open at a line's end joined with the following lines.
    fn lex(&mut self, text: &str) -> Result<()> {
        let mut open: Option<(Logical, usize)> = None; // a logical line and its `[` depth
        let mut content_seen = false;
        for (i, raw) in text.split('\n').enumerate() {
            let no = i + 1;
            let raw = raw.strip_suffix('\r').unwrap_or(raw);
            let body = strip_comment(raw);
            let trimmed = body.trim_end();
            if let Some((mut logical, depth)) = open.take() {
                let piece = trimmed.trim_start();
                if piece.is_empty() {
                    open = Some((logical, depth));
                    continue;
                }
                logical.text.push(' ');
                logical.segments.push((logical.text.len(), no));
                logical.text.push_str(piece);
                let depth = bracket_depth(piece, depth).map_err(|m| self.error(no, m))?;
                if depth == 0 {
                    self.lines.push(logical);
                } else {
                    open = Some((logical, depth));
                }
                continue;
            }
            if trimmed.trim_start().is_empty() {
                continue;
            }
            if !content_seen && (trimmed.starts_with('%') || trimmed == "---") {
                // `%YAML:1.0` (OpenCV) or `%YAML 1.2`, and the document start marker.
                continue;
            }
            if trimmed == "---" || trimmed == "..." {
                return Err(self.error(no, "a second YAML document in one file is not supported"));
            }
            let indent_part = &trimmed[..trimmed.len() - trimmed.trim_start().len()];
            if indent_part.contains('\t') {
                return Err(self.error(no, "tab in indentation (YAML indents with spaces)"));
            }
            content_seen = true;
            let text = trimmed.trim_start().to_string();
            let depth = bracket_depth(&text, 0).map_err(|m| self.error(no, m))?;
            let logical = Logical {
                line: no,
                indent: indent_part.len(),
                text,
                segments: vec![(0, no)],
            };
            if depth == 0 {
                self.lines.push(logical);
            } else {
                open = Some((logical, depth));
            }
        }
        if let Some((logical, _)) = open {
            return Err(self.error(
                logical.line,
                "a list `[` opened here is never closed with `]`",
            ));
        }
        Ok(())
    }

    /// The block (map or block list) whose first line is the current one, at `indent`.
    fn block(&mut self, indent: usize) -> Result<Node> {
        let first = &self.lines[self.at];
        if is_list_item(&first.text) {
            self.list(indent)
        } else {
            self.map(indent)
        }
    }

    fn map(&mut self, indent: usize) -> Result<Node> {
        let start = self.lines[self.at].line;
        let mut entries: Vec<(String, Node)> = Vec::new();
        while let Some(l) = self.lines.get(self.at) {
            if l.indent < indent {
                break;
            }
            if l.indent > indent {
                return Err(self.error(l.line, "unexpected indentation"));
            }
            if is_list_item(&l.text) {
                return Err(self.error(
                    l.line,
                    "a list item `- …` where a `key: value` line was expected",
                ));
            }
            let line = l.line;
            let (key, rest, rest_at) = split_key(&l.text).ok_or_else(|| {
                self.error(
                    line,
                    format!("expected `key: value`, found `{}`", super::shorten(&l.text)),
                )
            })?;
            if entries.iter().any(|(k, _)| *k == key) {
                return Err(self.error(line, format!("key `{key}` appears twice in one map")));
            }
            let value = if rest.is_empty() {
                self.at += 1;
                match self.lines.get(self.at) {
                    // A block value starts on the key's line, so that "missing key" and
                    // "wrong length" errors name the line of `key:`.
                    Some(next) if next.indent > indent => {
                        let child = next.indent;
                        Node {
                            line,
                            ..self.block(child)?
                        }
                    }
                    // PyYAML writes a block list at its key's own indentation.
                    Some(next) if next.indent == indent && is_list_item(&next.text) => Node {
                        line,
                        ..self.list(indent)?
                    },
                    _ => Node {
                        line,
                        value: Value::Null,
                    },
                }
            } else {
                let rest = rest.to_string();
                let node = self.inline(self.at, &rest, rest_at)?;
                self.at += 1;
                node
            };
            entries.push((key, value));
        }
        Ok(Node {
            line: start,
            value: Value::Map(entries),
        })
    }

    fn list(&mut self, indent: usize) -> Result<Node> {
        let start = self.lines[self.at].line;
        let mut items = Vec::new();
        while let Some(l) = self.lines.get(self.at) {
            if l.indent != indent || !is_list_item(&l.text) {
                if l.indent > indent {
                    return Err(self.error(l.line, "unexpected indentation in a list"));
                }
                break;
            }
            let line = l.line;
            let rest = l.text[1..].trim_start().to_string();
            let rest_at = l.text.len() - rest.len();
            if rest.is_empty() {
                self.at += 1;
                match self.lines.get(self.at) {
                    Some(next) if next.indent > indent => {
                        let child = next.indent;
                        items.push(self.block(child)?);
                    }
                    _ => items.push(Node {
                        line,
                        value: Value::Null,
                    }),
                }
                continue;
            }
            if !rest.starts_with(['[', '\'', '"']) && split_key(&rest).is_some() {
                return Err(self.error(
                    line,
                    "a map inside a list item (`- key: value`) is not supported here",
                ));
            }
            let node = self.inline(self.at, &rest, rest_at)?;
            self.at += 1;
            items.push(node);
        }
        Ok(Node {
            line: start,
            value: Value::List(items),
        })
    }

    /// A value written on the line itself: a scalar or a flow list. `at` is its byte offset
    /// in the logical line (for the physical line of each list element).
    fn inline(&self, logical: usize, text: &str, at: usize) -> Result<Node> {
        let l = &self.lines[logical];
        let line = l.line_at(at);
        if text.starts_with(FLOW_MAP_OPEN as char) {
            return Err(self.error(
                line,
                "flow maps `{…}` are not supported: write the map in block style, one key per line",
            ));
        }
        if text.starts_with(['&', '*', '!', '|', '>']) {
            return Err(self.error(
                line,
                format!(
                    "`{}`: anchors, aliases, tags and block scalars are not supported",
                    super::shorten(text)
                ),
            ));
        }
        if text.starts_with('[') {
            let mut pos = 0;
            let node = self.flow_list(l, text, at, &mut pos)?;
            if !text[pos..].trim().is_empty() {
                return Err(self.error(
                    l.line_at(at + pos),
                    format!(
                        "unexpected `{}` after the closing `]`",
                        super::shorten(text[pos..].trim())
                    ),
                ));
            }
            return Ok(node);
        }
        let s = scalar(text).map_err(|m| self.error(line, m))?;
        Ok(Node {
            line,
            value: Value::Scalar(s),
        })
    }

    /// Parses the flow list starting at `text[*pos] == '['`, leaving `*pos` after its `]`.
    fn flow_list(&self, l: &Logical, text: &str, at: usize, pos: &mut usize) -> Result<Node> {
        let bytes = text.as_bytes();
        let line = l.line_at(at + *pos);
        debug_assert_eq!(bytes[*pos], b'[');
        *pos += 1;
        let mut items = Vec::new();
        loop {
            while *pos < bytes.len() && bytes[*pos] == b' ' {
                *pos += 1;
            }
            let Some(&c) = bytes.get(*pos) else {
                return Err(self.error(line, "a list `[` is never closed with `]`"));
            };
            if c == b']' {
                *pos += 1;
                return Ok(Node {
                    line,
                    value: Value::List(items),
                });
            }
            let item_line = l.line_at(at + *pos);
            if c == b'[' {
                items.push(self.flow_list(l, text, at, pos)?);
            } else if c == b',' {
                return Err(self.error(item_line, "an empty list element (two commas in a row)"));
            } else {
                let start = *pos;
                let mut quote: Option<u8> = None;
                while let Some(&b) = bytes.get(*pos) {
                    match quote {
                        Some(q) if b == q => quote = None,
                        Some(_) => {}
                        None if b == b'\'' || b == b'"' => quote = Some(b),
                        None if b == b',' || b == b']' => break,
                        None if b == b'[' || b == FLOW_MAP_OPEN => {
                            return Err(self
                                .error(item_line, "unexpected `[` or `{` inside a list element"));
                        }
                        None => {}
                    }
                    *pos += 1;
                }
                let s = scalar(text[start..*pos].trim()).map_err(|m| self.error(item_line, m))?;
                items.push(Node {
                    line: item_line,
                    value: Value::Scalar(s),
                });
            }
            while *pos < bytes.len() && bytes[*pos] == b' ' {
                *pos += 1;
            }
            match bytes.get(*pos) {
                Some(b',') => *pos += 1,
                Some(b']') => {}
                Some(_) => {
                    return Err(self.error(
                        l.line_at(at + *pos),
                        "expected `,` or `]` after a list element",
                    ));
                }
                None => return Err(self.error(line, "a list `[` is never closed with `]`")),
            }
        }
    }
}

fn is_list_item(text: &str) -> bool {
    text == "-" || text.starts_with("- ")
}

/// `key: rest` → (key, rest, byte offset of rest). The colon must be followed by a blank or
/// end the line (so `a:b` is a scalar); quoted keys are unquoted.
fn split_key(text: &str) -> Option<(String, &str, usize)> {
    let bytes = text.as_bytes();
    let mut quote: Option<u8> = None;
    for (i, &b) in bytes.iter().enumerate() {
        match quote {
            Some(q) if b == q => quote = None,
            Some(_) => {}
            None if (b == b'\'' || b == b'"') && i == 0 => quote = Some(b),
            None if b == b'[' || b == FLOW_MAP_OPEN => return None,
            None if b == b':' && (i + 1 == bytes.len() || bytes[i + 1] == b' ') => {
                let key = scalar(text[..i].trim()).ok()?;
                if key.is_empty() {
                    return None;
                }
                let rest_raw = &text[i + 1..];
                let rest = rest_raw.trim();
                let rest_at = i + 1 + (rest_raw.len() - rest_raw.trim_start().len());
                return Some((key, rest, rest_at));
            }
            None => {}
        }
    }
    None
}

/// A plain or quoted scalar's text.
fn scalar(text: &str) -> std::result::Result<String, String> {
    for q in ['\'', '"'] {
        if let Some(inner) = text.strip_prefix(q) {
            return match inner.strip_suffix(q) {
                Some(s) if !s.contains(q) => Ok(s.to_string()),
                _ => Err(format!("unterminated or malformed quoted value `{text}`")),
            };
        }
    }
    Ok(text.to_string())
}

/// The line without its comment: a `#` at the start or after a blank, outside quotes.
fn strip_comment(line: &str) -> &str {
    let bytes = line.as_bytes();
    let mut quote: Option<u8> = None;
    for (i, &b) in bytes.iter().enumerate() {
        match quote {
            Some(q) if b == q => quote = None,
            Some(_) => {}
            // A quote opens a quoted scalar only where one can start (`it's` is plain text).
            None if (b == b'\'' || b == b'"')
                && (i == 0 || matches!(bytes[i - 1], b' ' | b'[' | b',' | b':')) =>
            {
                quote = Some(b);
            }
            None if b == b'#' && (i == 0 || matches!(bytes[i - 1], b' ' | b'\t')) => {
                return &line[..i];
            }
            None => {}
        }
    }
    line
}

/// The `[` nesting depth after `text`, starting from `depth`; an error for a `]` too many.
fn bracket_depth(text: &str, mut depth: usize) -> std::result::Result<usize, String> {
    let mut quote: Option<char> = None;
    for c in text.chars() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None if c == '\'' || c == '"' => quote = Some(c),
            None if c == '[' => depth += 1,
            None if c == ']' => {
                depth = depth
                    .checked_sub(1)
                    .ok_or_else(|| "a `]` without its `[`".to_string())?;
            }
            None => {}
        }
    }
    Ok(depth)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<YamlFile> {
        YamlFile::parse(Path::new("t.yaml"), text)
    }

    fn parse_err(text: &str) -> (usize, String) {
        match parse(text).unwrap_err() {
            DataError::Parse { line, message, .. } => (line, message),
            e => panic!("{e:?}"),
        }
    }

    #[test]
    fn reads_opencv_and_kalibr_styles() {
        let y = parse(
            "%YAML:1.0\n# c\nT_BS:\n  cols: 4\n  data: [1, 2,\n         3, 4] # tail\nname: 'a # b'\ncam0:\n  T:\n  - [1.0, 2.0]\n  - [3.0, 4.0]\n  k: [-0.1, 2e-5,\n    7]\n  empty:\n",
        )
        .unwrap();
        let t = y.get(&y.root, "T_BS").unwrap();
        assert_eq!(t.line, 3, "a block value is at its key's line");
        assert_eq!(y.usize(y.get(t, "cols").unwrap(), "cols").unwrap(), 4);
        let data = y.get(t, "data").unwrap();
        assert_eq!(
            y.f64_list(data, "data", Some(4)).unwrap(),
            [1.0, 2.0, 3.0, 4.0]
        );
        // Elements keep their physical lines.
        let items = y.list(data, "data").unwrap();
        assert_eq!((items[1].line, items[2].line), (5, 6));
        assert_eq!(
            y.str(y.get(&y.root, "name").unwrap(), "name").unwrap(),
            "a # b"
        );
        let cam = y.get(&y.root, "cam0").unwrap();
        let rows = y.list(y.get(cam, "T").unwrap(), "T").unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(y.f64_list(&rows[1], "row", Some(2)).unwrap(), [3.0, 4.0]);
        assert_eq!(rows[1].line, 11);
        let k = y.get(cam, "k").unwrap();
        assert_eq!(y.f64_list(k, "k", None).unwrap(), [-0.1, 2e-5, 7.0]);
        assert_eq!(y.get(cam, "empty").unwrap().value, Value::Null);
    }

    #[test]
    fn malformed_input_names_the_line() {
        assert_eq!(parse_err("a: 1\n  b: 2\n").0, 2);
        // `b: 3` is taken into the open list, which never closes.
        assert_eq!(parse_err("a: [1, 2\nb: 3\n").0, 1);
        assert!(parse_err("a: [1, 2,\n").1.contains("never closed"));
        assert_eq!(
            parse_err("a: 1\na: 2\n"),
            (2, "key `a` appears twice in one map".into())
        );
        assert_eq!(parse_err("a: 1\njunk\n").0, 2);
        assert_eq!(parse_err("a: {b: 1}\n").0, 1);
        assert_eq!(parse_err("a: [1,,2]\n").0, 1);
        assert_eq!(parse_err("a: [1] x\n").0, 1);
        assert_eq!(parse_err("a:\n\t- 1\n").0, 2);
        assert_eq!(parse_err("a: 1]\n").0, 1);
        let y = parse("a: [1, x,\n  3]\nb: 1\n").unwrap();
        let a = y.get(&y.root, "a").unwrap();
        match y.f64_list(a, "a", None).unwrap_err() {
            DataError::Parse { line, message, .. } => {
                assert_eq!(line, 1);
                assert!(message.contains("`x` is not a number"), "{message}");
            }
            e => panic!("{e:?}"),
        }
        match y.f64_list(a, "a", Some(4)).unwrap_err() {
            DataError::Parse { line, message, .. } => {
                assert_eq!(line, 1);
                assert!(
                    message.contains("must have 4 numbers, found 3"),
                    "{message}"
                );
            }
            e => panic!("{e:?}"),
        }
        let e = y.require(&y.root, "c", "the file").unwrap_err().to_string();
        assert!(e.contains("no `c:`"), "{e}");
    }
}
