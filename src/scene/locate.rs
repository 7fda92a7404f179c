//! Where a field of a RON document is: a small scanner that records the line
//! and column of every field name and list element by its path
//! (`species[2].shape.radius`), so that errors found after parsing (a negative
//! radius, an unknown material) still point into the file. It never judges
//! the document: syntax errors are the parser's.

use std::collections::HashMap;

/// Line and column (1-based) of each path in a RON text.
#[derive(Debug, Default, Clone)]
pub struct Locations {
    at: HashMap<String, (usize, usize)>,
    /// In document order, for "which field was being read at this position".
    order: Vec<((usize, usize), String)>,
}

#[derive(Debug)]
struct Frame {
    /// Path of this container.
    path: String,
    /// Element index (lists, tuples).
    index: usize,
    /// Whether the container holds `name: value` fields.
    named: bool,
    /// Current field's path, if any.
    field: Option<String>,
    /// Whether the next token starts an element.
    fresh: bool,
}

impl Locations {
    /// Scan a RON text. Never fails: an unbalanced text just yields fewer
    /// locations.
    pub fn scan(text: &str) -> Locations {
        let mut loc = Locations::default();
        walk(text, |path, pos| {
            loc.record(path, pos);
            true
        });
        loc
    }

    fn record(&mut self, path: String, pos: (usize, usize)) {
        self.order.push((pos, path.clone()));
        let _ = self.at.entry(path).or_insert(pos);
    }

    /// Position of `path`, or of its longest recorded prefix; (1, 1) if none.
    pub fn find(&self, path: &str) -> (usize, usize) {
        let mut p = path.to_string();
        loop {
            if let Some(pos) = self.at.get(&p) {
                return *pos;
            }
            match p.rfind(['.', '[']) {
                Some(k) => p.truncate(k),
                None => return (1, 1),
            }
        }
    }

    /// The innermost field recorded at or before a position: the field a
    /// parser error at that position belongs to.
    pub fn field_at(&self, pos: (usize, usize)) -> Option<&str> {
        self.order
            .iter()
            .rev()
            .find(|(p, _)| *p <= pos)
            .map(|(_, path)| path.as_str())
    }
}

/// Position of `path` in `text` (or of its longest prefix), scanning only as
/// far as needed and keeping nothing else: cheap on scenes with many
/// particles.
pub fn find(text: &str, path: &str) -> (usize, usize) {
    let mut best: Option<(usize, (usize, usize))> = None;
    walk(text, |p, pos| {
        if p == path {
            best = Some((usize::MAX, pos));
            return false;
        }
        let prefix = path.starts_with(p.as_str())
            && matches!(path.as_bytes().get(p.len()), Some(b'.') | Some(b'['));
        if prefix && best.is_none_or(|(len, _)| p.len() > len) {
            best = Some((p.len(), pos));
        }
        true
    });
    best.map_or((1, 1), |(_, pos)| pos)
}

/// The innermost field that starts at or before `at`, scanning no further.
pub fn field_at(text: &str, at: (usize, usize)) -> Option<String> {
    let mut last = None;
    walk(text, |p, pos| {
        if pos > at {
            return false;
        }
        last = Some(p);
        true
    });
    last
}

/// The deepest nesting whose paths are recorded.
const MAX_DEPTH: usize = 64;

/// Visit every field name and list element of a RON text in document order
/// with its path and position, until `visit` returns false.
fn walk(text: &str, mut visit: impl FnMut(String, (usize, usize)) -> bool) {
    let chars = text.as_bytes();
    let (mut line, mut col) = (1usize, 1usize);
    let mut stack: Vec<Frame> = Vec::new();
    let mut i = 0;
    // Columns count characters: UTF-8 continuation bytes do not advance.
    let advance = |c: u8, line: &mut usize, col: &mut usize| {
        if c == b'\n' {
            *line += 1;
            *col = 1;
        } else if c & 0xC0 != 0x80 {
            *col += 1;
        }
    };
    while i < chars.len() {
        let c = chars[i];
        if c.is_ascii_whitespace() {
            advance(c, &mut line, &mut col);
            i += 1;
            continue;
        }
        if c == b'/' && chars.get(i + 1) == Some(&b'/') {
            while i < chars.len() && chars[i] != b'\n' {
                i += 1;
                col += 1;
            }
            continue;
        }
        if c == b'/' && chars.get(i + 1) == Some(&b'*') {
            // Block comments nest in RON.
            let mut depth = 0usize;
            while i < chars.len() {
                let pair = (chars[i], chars.get(i + 1).copied());
                if pair == (b'/', Some(b'*')) {
                    depth += 1;
                } else if pair == (b'*', Some(b'/')) {
                    depth -= 1;
                } else {
                    advance(chars[i], &mut line, &mut col);
                    i += 1;
                    continue;
                }
                i += 2;
                col += 2;
                if depth == 0 {
                    break;
                }
            }
            continue;
        }
        let pos = (line, col);
        // An element starts here: record its index path.
        if let Some(top) = stack.last_mut()
            && top.fresh
            && !matches!(c, b')' | b']' | b'}')
        {
            top.fresh = false;
            if !top.named {
                let p = format!("{}[{}]", top.path, top.index);
                if !visit(p, pos) {
                    return;
                }
            }
        }
        if c.is_ascii_alphabetic() || c == b'_' {
            let start = i;
            while i < chars.len() && (chars[i].is_ascii_alphanumeric() || chars[i] == b'_') {
                i += 1;
            }
            let word = String::from_utf8_lossy(&chars[start..i]).into_owned();
            col += i - start;
            // A raw string, r"…" or r#"…"#: no escapes, and it ends only at
            // a quote followed by as many #.
            if (word == "r" || word == "br") && matches!(chars.get(i), Some(b'"' | b'#')) {
                let hashes = chars[i..].iter().take_while(|&&h| h == b'#').count();
                if chars.get(i + hashes) == Some(&b'"') {
                    i += hashes + 1;
                    col += hashes + 1;
                    while i < chars.len() {
                        let closes = chars[i] == b'"'
                            && chars
                                .get(i + 1..i + 1 + hashes)
                                .is_some_and(|h| h.iter().all(|&b| b == b'#'));
                        if closes {
                            i += hashes + 1;
                            col += hashes + 1;
                            break;
                        }
                        advance(chars[i], &mut line, &mut col);
                        i += 1;
                    }
                    continue;
                }
            }
            // Look ahead for ':' (a field name) past spaces.
            let mut j = i;
            while j < chars.len() && chars[j] == b' ' {
                j += 1;
            }
            if chars.get(j) == Some(&b':')
                && let Some(top) = stack.last_mut()
            {
                top.named = true;
                let p = if top.path.is_empty() {
                    word.clone()
                } else {
                    format!("{}.{}", top.path, word)
                };
                top.field = Some(p.clone());
                if !visit(p, pos) {
                    return;
                }
            }
            continue;
        }
        if c == b'"' {
            i += 1;
            col += 1;
            while i < chars.len() && chars[i] != b'"' {
                if chars[i] == b'\\' {
                    i += 1;
                    col += 1;
                }
                if i < chars.len() {
                    advance(chars[i], &mut line, &mut col);
                    i += 1;
                }
            }
            i += 1;
            col += 1;
            continue;
        }
        match c {
            b'(' | b'[' | b'{' => {
                let path = match stack.last() {
                    None => String::new(),
                    // No scene nests this deep: past it paths stop growing,
                    // so that a text of brackets costs linear time.
                    Some(_) if stack.len() >= MAX_DEPTH => "…".to_string(),
                    Some(top) if top.named => top.field.clone().unwrap_or_default(),
                    Some(top) => format!("{}[{}]", top.path, top.index),
                };
                stack.push(Frame {
                    path,
                    index: 0,
                    named: false,
                    field: None,
                    fresh: true,
                });
            }
            b')' | b']' | b'}' => {
                let _ = stack.pop();
            }
            b',' => {
                if let Some(top) = stack.last_mut() {
                    top.index += 1;
                    top.fresh = true;
                }
            }
            _ => {}
        }
        advance(c, &mut line, &mut col);
        i += 1;
    }
}

/// Byte offset of a (line, col) position (columns count characters).
fn offset_of(text: &str, line: usize, col: usize) -> Option<usize> {
    let mut l = 1;
    let mut c = 1;
    for (k, ch) in text.char_indices() {
        if l == line && c == col {
            return Some(k);
        }
        if ch == '\n' {
            l += 1;
            c = 1;
        } else {
            c += 1;
        }
    }
    None
}

/// (line, col) of a byte offset.
pub fn position_of(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |s| s.chars().count()) + 1;
    (line, col)
}

/// Byte span of the value of the field whose name starts at (line, col):
/// from after its `:` to the end of the balanced value.
pub fn value_span(text: &str, line: usize, col: usize) -> Option<(usize, usize)> {
    let name = offset_of(text, line, col)?;
    let colon = name + text[name..].find(':')? + 1;
    let bytes = text.as_bytes();
    let mut k = colon;
    while k < bytes.len() && (bytes[k] as char).is_whitespace() {
        k += 1;
    }
    let start = k;
    let mut depth = 0i32;
    let mut in_string = false;
    while k < bytes.len() {
        let b = bytes[k];
        if in_string {
            if b == b'\\' {
                k += 1;
            } else if b == b'"' {
                in_string = false;
            }
        } else {
            match b {
                b'"' => in_string = true,
                b'(' | b'[' | b'{' => depth += 1,
                b')' | b']' | b'}' => {
                    if depth == 0 {
                        break;
                    }
                    depth -= 1;
                }
                b',' if depth == 0 => break,
                b'/' if bytes.get(k + 1) == Some(&b'/') => {
                    while k < bytes.len() && bytes[k] != b'\n' {
                        k += 1;
                    }
                    continue;
                }
                _ => {}
            }
        }
        k += 1;
    }
    Some((start, k))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_nested_fields_and_elements() {
        let text = "(\n  a: 1,\n  list: [\n    (x: 1.0),\n    Sphere(radius: -1.0),\n  ],\n)";
        let loc = Locations::scan(text);
        assert_eq!(loc.find("a"), (2, 3));
        assert_eq!(loc.find("list[1]"), (5, 5));
        assert_eq!(loc.find("list[1].radius"), (5, 12));
        assert_eq!(loc.find("list[0].x"), (4, 6));
        assert_eq!(loc.find("list[1].missing"), (5, 5));
        assert_eq!(loc.field_at((5, 20)), Some("list[1].radius"));
        for path in [
            "a",
            "list[1]",
            "list[1].radius",
            "list[0].x",
            "list[1].missing",
            "nothing",
        ] {
            assert_eq!(find(text, path), loc.find(path), "{path}");
        }
        assert_eq!(field_at(text, (5, 20)).as_deref(), Some("list[1].radius"));
        let (l, c) = loc.find("list[1].radius");
        let (a, b) = value_span(text, l, c).unwrap();
        assert_eq!(&text[a..b], "-1.0");
        assert_eq!(position_of(text, a), (5, 20));
    }

    /// What the parser skips the scanner skips too: raw strings holding
    /// quotes, brackets and comment marks, and nested block comments.
    #[test]
    fn raw_strings_and_nested_comments_are_skipped() {
        let text = "(\n  name: r#\"a \"(quoted\" [ /* name\"#,\n  /* outer /* inner */ still: 1, */\n  b: r\"x\\\",\n  c: 2,\n)";
        let loc = Locations::scan(text);
        assert_eq!(loc.find("name"), (2, 3));
        assert_eq!(loc.find("b"), (4, 3));
        assert_eq!(loc.find("c"), (5, 3));
        assert_eq!(loc.find("still"), (1, 1), "a field inside a comment");
        assert_eq!(find(text, "c"), (5, 3));
    }

    /// Deep nesting records paths of bounded length, so that a text of
    /// brackets costs time and memory linear in its length.
    #[test]
    fn deep_nesting_keeps_paths_short() {
        let text = format!("(a: {}{})", "[".repeat(40_000), "]".repeat(40_000));
        let loc = Locations::scan(&text);
        let longest = loc.order.iter().map(|(_, p)| p.len()).max().unwrap();
        assert!(longest < 8 * MAX_DEPTH, "a path of {longest} bytes");
    }
}
