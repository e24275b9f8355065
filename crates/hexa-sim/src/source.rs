//! Where a problem-file error is: the file, the key and its line, in one line of text.

use std::fmt;
use std::path::Path;

use hexa_control::ConfigError;

/// A problem-file error: `file:line: key: message`, one line.
#[derive(Debug, Clone, PartialEq)]
pub struct ProblemError {
    /// The file, as given.
    pub file: String,
    /// The dotted key (`controller.horizon`), empty for the whole file.
    pub key: String,
    /// The key's line, when the file has one for it.
    pub line: Option<usize>,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for ProblemError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file)?;
        if let Some(l) = self.line {
            write!(f, ":{l}")?;
        }
        if !self.key.is_empty() {
            write!(f, ": {}", self.key)?;
        }
        // Keep it to one line whatever the parser said.
        let msg: String = self
            .message
            .split_whitespace()
            .collect::<Vec<_>>()
            .join(" ");
        write!(f, ": {msg}")
    }
}

impl std::error::Error for ProblemError {}

/// Where a key sits in the file, for error messages.
pub(crate) struct Source<'a> {
    pub(crate) file: &'a str,
    pub(crate) text: &'a str,
    pub(crate) doc: Option<toml_edit::Document<&'a str>>,
}

impl<'a> Source<'a> {
    /// `text`, named `file` in errors, with its layout parsed for the errors' lines (none
    /// if it is not TOML: the parse names that).
    pub(crate) fn new(file: &'a str, text: &'a str) -> Self {
        Self {
            file,
            text,
            doc: toml_edit::Document::parse(text).ok(),
        }
    }

    pub(crate) fn line_of_offset(&self, offset: usize) -> usize {
        self.text[..offset.min(self.text.len())]
            .matches('\n')
            .count()
            + 1
    }

    /// Line of `path` (segments: table keys or array indices), or of the closest parent
    /// that exists.
    pub(crate) fn line_of(&self, path: &[&str]) -> Option<usize> {
        use toml_edit::Item;
        #[derive(Clone, Copy)]
        enum Node<'n> {
            Item(&'n Item),
            Table(&'n toml_edit::Table),
        }
        let doc = self.doc.as_ref()?;
        let mut node = Node::Table(doc.as_table());
        let mut best = None;
        for seg in path {
            let next = match (node, seg.parse::<usize>()) {
                (Node::Item(Item::ArrayOfTables(a)), Ok(i)) => a.get(i).map(Node::Table),
                (Node::Item(it), Ok(i)) => it.get(i).map(Node::Item),
                (Node::Item(it), Err(_)) => it.get(seg).map(Node::Item),
                (Node::Table(t), Err(_)) => t.get(seg).map(Node::Item),
                (Node::Table(_), Ok(_)) => None,
            };
            let Some(n) = next else { break };
            let span = match n {
                Node::Item(i) => i.span(),
                Node::Table(t) => t.span(),
            };
            if span.is_some() {
                best = span;
            }
            node = n;
        }
        best.map(|s| self.line_of_offset(s.start))
    }

    pub(crate) fn err(&self, path: &[&str], message: impl Into<String>) -> ProblemError {
        ProblemError {
            file: self.file.to_string(),
            key: path.join("."),
            line: self.line_of(path),
            message: message.into(),
        }
    }
}

/// A file's name (for messages) and its text, or an error saying why it has none.
pub(crate) fn read_text(path: &Path) -> Result<(String, String), ProblemError> {
    let file = path.display().to_string();
    let whole_file = |message: String| ProblemError {
        file: file.clone(),
        key: String::new(),
        line: None,
        message,
    };
    let bytes = std::fs::read(path).map_err(|e| whole_file(format!("cannot read: {e}")))?;
    let text = String::from_utf8(bytes).map_err(|e| {
        whole_file(format!(
            "not UTF-8 text (byte {})",
            e.utf8_error().valid_up_to()
        ))
    })?;
    Ok((file, text))
}

impl Source<'_> {
    pub(crate) fn toml_error(&self, e: &toml::de::Error, path: &str) -> ProblemError {
        let line = e.span().map(|s| self.line_of_offset(s.start)).or_else(|| {
            let segs: Vec<&str> = path
                .split(['.', '[', ']'])
                .filter(|s| !s.is_empty())
                .collect();
            self.line_of(&segs)
        });
        ProblemError {
            file: self.file.to_string(),
            key: path.to_string(),
            line,
            message: e.message().to_string(),
        }
    }
}

impl Source<'_> {
    /// A library type's [`ConfigError`] at the key it names, under `table` (`""` for the
    /// top level, `"controller"` for the controller's settings).
    pub(crate) fn config(&self, table: &str, e: &ConfigError) -> ProblemError {
        let key = if table.is_empty() {
            e.field.clone()
        } else {
            format!("{table}.{}", e.field)
        };
        let path: Vec<&str> = key.split('.').collect();
        self.err(&path, e.reason.clone())
    }
}

/// One number for every entry, or one per entry (weights, sensor noise).
#[derive(Debug, serde::Deserialize, serde::Serialize, schemars::JsonSchema, Clone)]
#[serde(untagged)]
pub(crate) enum Scalars {
    One(f64),
    Many(Vec<f64>),
}

/// One number for every entry, or `N` numbers; `path` names the key in errors.
pub(crate) fn expand_at<const N: usize>(
    src: &Source,
    path: &[&str],
    s: &Scalars,
) -> Result<[f64; N], ProblemError> {
    let v: [f64; N] = match s {
        Scalars::One(x) => [*x; N],
        Scalars::Many(v) if v.len() == N => std::array::from_fn(|i| v[i]),
        Scalars::Many(v) => {
            return Err(src.err(
                path,
                format!("has {} entries: give one number or {N}", v.len()),
            ))
        }
    };
    Ok(v)
}
