//! Weka ARFF, in the two layouts the UEA/UCR archive uses.
//!
//! - **Relational** (UEA multivariate): one `relational` attribute whose inner attributes are
//!   numeric (the time points) and a nominal class. Each row is `'<dim 0>\n<dim 1>\n…',class`:
//!   the quoted relational value holds one line per dimension (separated by the `\n` escape or a
//!   real newline), each a comma-separated series. Sensors `dim_0`, `dim_1`, ….
//! - **Flat** (UCR univariate): every attribute besides the class is numeric, one per time
//!   point. One sensor, `value`.
//!
//! Each row is an object with id `0`, `1`, … in file order and `t` = 0, 1, 2, …. `?` (or
//! `NaN`) is missing. ARFF gives every object the same number of time points, so the archive
//! pads shorter series with `?`: readings at the end that are missing in every dimension are
//! dropped, which gives such an object its own length back.
//!
//! Two passes, as for every source: [`ArffSource::open`] reads the header and validates every
//! row (keeping only counts), then [`PanelSource::next_object`] re-reads the data section one
//! row, that is one object, at a time.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::{Location, SourceError};
use crate::panel::{RecordedObject, SensorMeta, Series, Split};
use crate::sources::ts::{
    LineReader, changed_since_open, parse_number, preview, split_from_file_name,
};
use crate::sources::{ImportOptions, PanelSource};

/// A validated ARFF file, streamed object by object.
#[derive(Debug)]
pub struct ArffSource {
    path: PathBuf,
    sensors: Vec<SensorMeta>,
    schema: ArffSchema,
    split: Option<Split>,
    /// Line number and byte offset of the `@data` line's end: where the rows start.
    data_start: (u64, u64),
    objects: usize,
    reader: Option<LineReader>,
    next_id: usize,
}

impl ArffSource {
    /// Opens `path` and validates all of it: the header, then every row.
    ///
    /// Fails on the first problem with the file and line, so that an import which would fail
    /// fails here, before anything is written.
    pub fn open(path: &Path, options: &ImportOptions) -> Result<Self, SourceError> {
        let mut lines = LineReader::open(path)?;
        let attributes = read_header(&mut lines)?;
        let data_start = lines.position();
        let mut schema = ArffSchema::new(path, attributes, data_start.0)?;
        schema.label_optional = options.label_optional;
        let mut per_label: BTreeMap<String, usize> = BTreeMap::new();
        let mut objects = 0;
        while let Some((n, tokens)) = read_row(&mut lines, path, schema.multiline())? {
            let (label, _) = schema.parse_row(path, n, tokens)?;
            *per_label.entry(label).or_default() += 1;
            objects += 1;
        }
        if objects == 0 {
            return Err(SourceError::invalid(
                Location::line(path, data_start.0),
                "no data rows after @data (expected one object per row)",
            ));
        }
        let sensors: Vec<SensorMeta> = match schema.layout {
            Layout::Flat => vec![SensorMeta::continuous("value")],
            Layout::Relational { .. } => (0..schema.dims.map_or(0, |(d, _)| d))
                .map(|k| SensorMeta::continuous(format!("dim_{k}")))
                .collect(),
        };
        options.check_declarations(path, &sensors)?;
        if !options.discrete.is_empty() {
            return Err(SourceError::invalid(
                Location::file(path),
                "--discrete is not supported for ARFF files: every time series is read as \
                 continuous",
            ));
        }
        tracing::debug!(file = %path.display(), objects, ?per_label, "validated ARFF file");
        Ok(ArffSource {
            path: path.to_path_buf(),
            sensors,
            schema,
            split: split_from_file_name(path, "arff"),
            data_start,
            objects,
            reader: None,
            next_id: 0,
        })
    }
}

impl PanelSource for ArffSource {
    fn sensors(&self) -> &[SensorMeta] {
        &self.sensors
    }

    fn object_count(&self) -> Option<usize> {
        Some(self.objects)
    }

    fn next_object(&mut self) -> Result<Option<RecordedObject>, SourceError> {
        if self.next_id >= self.objects {
            return Ok(None);
        }
        if self.reader.is_none() {
            let (line, offset) = self.data_start;
            self.reader = Some(LineReader::open_at(&self.path, offset, line)?);
        }
        let Some(reader) = self.reader.as_mut() else {
            return Ok(None);
        };
        let Some((n, tokens)) = read_row(reader, &self.path, self.schema.multiline())? else {
            return Err(changed_since_open(
                &self.path,
                reader.position().0,
                self.objects,
                self.next_id,
            ));
        };
        let (label, series) = self.schema.parse_row(&self.path, n, tokens)?;
        let id = self.next_id;
        self.next_id += 1;
        let len = series.first().map_or(0, Vec::len);
        Ok(Some(RecordedObject {
            id: id.to_string(),
            label,
            split: self.split,
            t: (0..len).map(|i| i as f64).collect(),
            series: series.into_iter().map(Series::Continuous).collect(),
        }))
    }

    fn origin(&self) -> String {
        format!("arff file {}", self.path.display())
    }
}

/// An attribute's type, as far as dfr reads it.
#[derive(Debug, Clone, PartialEq)]
enum Kind {
    /// `numeric`, `real` or `integer`.
    Numeric,
    /// `{a,b,…}`, with its values.
    Nominal(Vec<String>),
    /// `string`.
    Text,
    /// `relational`, with its inner (numeric) attributes' count.
    Relational(usize),
}

impl Kind {
    fn name(&self) -> &'static str {
        match self {
            Kind::Numeric => "numeric",
            Kind::Nominal(_) => "nominal",
            Kind::Text => "string",
            Kind::Relational(_) => "relational",
        }
    }
}

/// An `@attribute` line.
#[derive(Debug, Clone)]
struct Attribute {
    name: String,
    kind: Kind,
    line: u64,
}

/// How rows map to objects.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Layout {
    /// Every attribute besides the class is a time point of the one sensor `value`.
    Flat,
    /// Attribute `relational` holds the dimensions, each with `points` time points.
    Relational { relational: usize, points: usize },
}

/// The header, resolved into a layout, plus what the first row fixes.
#[derive(Debug, Clone)]
struct ArffSchema {
    attributes: Vec<Attribute>,
    class: usize,
    layout: Layout,
    /// Relational layout: the number of dimensions and the line of the row that fixed it.
    dims: Option<(usize, u64)>,
    /// Whether a missing class value (`?`) is an unknown label (new recordings to classify)
    /// rather than an error.
    label_optional: bool,
}

/// Reads the header up to and including `@data`: the top-level attributes, with relational
/// attributes' inner attributes checked to be numeric.
fn read_header(lines: &mut LineReader) -> Result<Vec<Attribute>, SourceError> {
    let path = lines.path().to_path_buf();
    let mut attributes = Vec::new();
    // The relational attribute whose inner attributes are being read, and their count.
    let mut open: Option<(Attribute, usize)> = None;
    loop {
        let Some((n, text)) = lines.next_line()? else {
            let last = lines.position().0.max(1);
            return Err(SourceError::invalid(
                Location::line(&path, last),
                "the file ends without an @data line (expected @relation, @attribute lines, \
                 then @data and the rows)",
            ));
        };
        let err = |message: String| SourceError::invalid(Location::line(&path, n), message);
        let text = text.trim();
        if text.is_empty() || text.starts_with('%') {
            continue;
        }
        let (keyword, rest) = text.split_once(char::is_whitespace).unwrap_or((text, ""));
        match keyword.to_ascii_lowercase().as_str() {
            "@relation" => {}
            "@attribute" => {
                let (name, kind) = parse_attribute(rest).map_err(err)?;
                let attribute = Attribute { name, kind, line: n };
                match (&mut open, &attribute.kind) {
                    (Some(_), Kind::Numeric) => {
                        if let Some((_, inner)) = open.as_mut() {
                            *inner += 1;
                        }
                    }
                    (Some((relational, _)), kind) => {
                        return Err(err(format!(
                            "inner attribute '{}' of relational attribute '{}' is {}; dfr reads \
                             relational attributes whose inner attributes are numeric (the time \
                             points)",
                            attribute.name,
                            relational.name,
                            kind.name()
                        )));
                    }
                    (None, Kind::Relational(_)) => open = Some((attribute, 0)),
                    (None, _) => attributes.push(attribute),
                }
            }
            "@end" => {
                let (name, _) = take_word(rest).map_err(err)?;
                match open.take() {
                    Some((relational, inner)) if relational.name == name || name.is_empty() => {
                        if inner == 0 {
                            return Err(err(format!(
                                "relational attribute '{}' has no inner attributes (time points)",
                                relational.name
                            )));
                        }
                        attributes.push(Attribute { kind: Kind::Relational(inner), ..relational });
                    }
                    Some((relational, _)) => {
                        return Err(err(format!(
                            "@end {name} does not close relational attribute '{}' (line {})",
                            relational.name, relational.line
                        )));
                    }
                    None => return Err(err("@end without an open relational attribute".into())),
                }
            }
            "@data" => {
                if let Some((relational, _)) = open {
                    return Err(err(format!(
                        "relational attribute '{}' (line {}) has no @end before @data",
                        relational.name, relational.line
                    )));
                }
                return Ok(attributes);
            }
            _ if keyword.starts_with('@') => {
                return Err(err(format!(
                    "unknown keyword '{keyword}' (expected @relation, @attribute, @end or @data)"
                )));
            }
            _ => {
                return Err(err(format!(
                    "data before the @data line: expected @relation, @attribute or @data, found \
                     '{}'",
                    preview(text)
                )));
            }
        }
    }
}

/// Parses what follows `@attribute`: the name (maybe quoted) and the type.
fn parse_attribute(rest: &str) -> Result<(String, Kind), String> {
    let (name, rest) = take_word(rest)?;
    if name.is_empty() {
        return Err("@attribute needs a name and a type".to_string());
    }
    let rest = rest.trim();
    if let Some(body) = rest.strip_prefix('{') {
        let Some(close) = body.rfind('}') else {
            return Err(format!(
                "attribute '{name}': the '{{' of its nominal values is never closed"
            ));
        };
        let mut tokens = Tokenizer::default();
        tokens.feed(&body[..close]).map_err(|m| format!("attribute '{name}': {m}"))?;
        if tokens.open_quote().is_some() {
            return Err(format!("attribute '{name}': unterminated quote in its nominal values"));
        }
        let values: Vec<String> = tokens.finish().into_iter().map(|t| t.text).collect();
        if values.iter().any(String::is_empty) {
            return Err(format!("attribute '{name}' declares an empty nominal value"));
        }
        return Ok((name, Kind::Nominal(values)));
    }
    let (word, after) = rest.split_once(char::is_whitespace).unwrap_or((rest, ""));
    let kind = match word.to_ascii_lowercase().as_str() {
        "numeric" | "real" | "integer" => Kind::Numeric,
        "string" => Kind::Text,
        "relational" => Kind::Relational(0),
        "date" => {
            return Err(format!(
                "attribute '{name}' is a date; date attributes are not supported (dfr reads time \
                 points as numeric attributes)"
            ));
        }
        "" => return Err(format!("attribute '{name}' has no type")),
        other => {
            return Err(format!(
                "attribute '{name}' has unknown type '{}' (expected numeric, real, integer, \
                 {{a,b,…}}, string, date or relational)",
                preview(other)
            ));
        }
    };
    let after = after.trim();
    if !after.is_empty() && !after.starts_with('%') {
        return Err(format!("attribute '{name}': unexpected '{}' after its type", preview(after)));
    }
    Ok((name, kind))
}

impl ArffSchema {
    /// Finds the class attribute and the layout.
    fn new(path: &Path, attributes: Vec<Attribute>, data_line: u64) -> Result<Self, SourceError> {
        let at =
            |line: u64, message: String| SourceError::invalid(Location::line(path, line), message);
        let named = attributes.iter().position(|a| {
            a.name.eq_ignore_ascii_case("class") || a.name.eq_ignore_ascii_case("target")
        });
        let class = match named {
            Some(i) if matches!(attributes[i].kind, Kind::Nominal(_)) => i,
            Some(i) => {
                let a = &attributes[i];
                return Err(at(
                    a.line,
                    format!(
                        "the class attribute '{}' is {}; dfr classifies and needs a nominal class \
                         attribute {{a,b,…}}",
                        a.name,
                        a.kind.name()
                    ),
                ));
            }
            None => match attributes.iter().rposition(|a| matches!(a.kind, Kind::Nominal(_))) {
                Some(i) => i,
                None => {
                    return Err(at(
                        data_line,
                        "the header declares no nominal class attribute {a,b,…}; dfr classifies \
                         and needs one"
                            .to_string(),
                    ));
                }
            },
        };
        let relational: Vec<usize> = (0..attributes.len())
            .filter(|&i| matches!(attributes[i].kind, Kind::Relational(_)))
            .collect();
        let layout = match relational.first() {
            Some(&r) => {
                if let Some(extra) =
                    attributes.iter().enumerate().find(|&(i, _)| i != r && i != class)
                {
                    return Err(at(
                        extra.1.line,
                        format!(
                            "attribute '{}' is extra: a relational (multivariate) ARFF has one \
                             relational attribute and the class attribute only",
                            extra.1.name
                        ),
                    ));
                }
                let points = match attributes[r].kind {
                    Kind::Relational(points) => points,
                    _ => 0,
                };
                Layout::Relational { relational: r, points }
            }
            None => {
                if let Some(a) = attributes
                    .iter()
                    .enumerate()
                    .find(|&(i, a)| i != class && a.kind != Kind::Numeric)
                    .map(|(_, a)| a)
                {
                    return Err(at(
                        a.line,
                        format!(
                            "attribute '{}' is {}; in a flat (univariate) ARFF every attribute \
                             besides the class must be numeric (one per time point)",
                            a.name,
                            a.kind.name()
                        ),
                    ));
                }
                if attributes.len() < 2 {
                    return Err(at(
                        data_line,
                        "the header declares no numeric attributes (time points)".to_string(),
                    ));
                }
                Layout::Flat
            }
        };
        Ok(ArffSchema { attributes, class, layout, dims: None, label_optional: false })
    }

    /// Whether a row's quoted value may go on over more lines (a relational value may hold real
    /// newlines between its dimensions).
    fn multiline(&self) -> bool {
        matches!(self.layout, Layout::Relational { .. })
    }

    /// Checks the row starting at line `n` and returns its label and its series (one per
    /// dimension, all as long as the object, without the trailing all-missing readings).
    fn parse_row(
        &mut self,
        path: &Path,
        n: u64,
        tokens: Vec<Token>,
    ) -> Result<(String, Vec<Vec<f64>>), SourceError> {
        let err = |message: String| SourceError::invalid(Location::line(path, n), message);
        if tokens.len() != self.attributes.len() {
            return Err(err(format!(
                "expected {} values separated by ',' (one per @attribute), found {}",
                self.attributes.len(),
                tokens.len()
            )));
        }
        let class = &self.attributes[self.class];
        let label = &tokens[self.class];
        let declared = match &class.kind {
            Kind::Nominal(values) => values.as_slice(),
            _ => &[],
        };
        let unknown = !label.quoted && label.text == "?";
        if unknown && !self.label_optional {
            return Err(err(format!(
                "the class value ('{}') is missing; every object needs a class label",
                class.name
            )));
        } else if !unknown && !declared.contains(&label.text) {
            return Err(err(format!(
                "class value '{}' is not among the values attribute '{}' declares ({{{}}})",
                preview(&label.text),
                class.name,
                declared.join(",")
            )));
        }
        let mut series = match self.layout {
            Layout::Flat => {
                let mut values = Vec::with_capacity(tokens.len());
                for (i, token) in tokens.iter().enumerate().filter(|&(i, _)| i != self.class) {
                    values.push(parse_number(&token.text).map_err(|m| {
                        err(format!("attribute '{}': {m}", self.attributes[i].name))
                    })?);
                }
                vec![values]
            }
            Layout::Relational { relational, points } => {
                let value = &tokens[relational];
                let mut dims = Vec::new();
                if value.quoted || value.text != "?" {
                    for line in value.text.split('\n').filter(|l| !l.trim().is_empty()) {
                        let k = dims.len();
                        let mut inner = Tokenizer::default();
                        inner.feed(line).map_err(|m| err(format!("dimension {k}: {m}")))?;
                        if inner.open_quote().is_some() {
                            return Err(err(format!("dimension {k}: unterminated quote")));
                        }
                        let inner = inner.finish();
                        if inner.len() != points {
                            return Err(err(format!(
                                "dimension {k} of the relational value has {} values, expected \
                                 {points} (one per inner @attribute of '{}')",
                                inner.len(),
                                self.attributes[relational].name
                            )));
                        }
                        let values = inner
                            .iter()
                            .enumerate()
                            .map(|(j, t)| {
                                parse_number(&t.text).map_err(|m| {
                                    err(format!("dimension {k}, value {}: {m}", j + 1))
                                })
                            })
                            .collect::<Result<Vec<f64>, _>>()?;
                        dims.push(values);
                    }
                }
                match self.dims {
                    _ if dims.is_empty() => {
                        return Err(err("the object has no readings (its relational value is \
                                        empty)"
                            .into()));
                    }
                    Some((d, first)) if d != dims.len() => {
                        return Err(err(format!(
                            "expected {d} dimensions (lines of the relational value) as in the \
                             row on line {first}, found {}",
                            dims.len()
                        )));
                    }
                    Some(_) => {}
                    None => self.dims = Some((dims.len(), n)),
                }
                dims
            }
        };
        let points = series.first().map_or(0, Vec::len);
        let len =
            (0..points).rposition(|i| series.iter().any(|s| !s[i].is_nan())).map_or(0, |i| i + 1);
        if len == 0 {
            return Err(err("the object has no readings (every value is missing)".into()));
        }
        for s in &mut series {
            s.truncate(len);
        }
        // A missing class value, accepted when labels are optional, is an unknown label.
        Ok((if unknown { String::new() } else { label.text.clone() }, series))
    }
}

/// Reads the next row of the data section (skipping blank and `%` lines) as its values, with
/// the line it starts on. With `multiline`, a quoted value may go on over more lines.
fn read_row(
    lines: &mut LineReader,
    path: &Path,
    multiline: bool,
) -> Result<Option<(u64, Vec<Token>)>, SourceError> {
    loop {
        let Some((n, text)) = lines.next_line()? else {
            return Ok(None);
        };
        let err =
            |line: u64, message: String| SourceError::invalid(Location::line(path, line), message);
        let start = text.trim_start();
        if start.is_empty() || start.starts_with('%') {
            continue;
        }
        if start.starts_with('{') {
            return Err(err(
                n,
                "sparse rows ({index value, …}) are not supported; write the rows in full".into(),
            ));
        }
        if start.starts_with('@') {
            return Err(err(n, format!("keyword '{}' after @data", preview(start))));
        }
        let mut tokens = Tokenizer::default();
        tokens.feed(text).map_err(|m| err(n, m))?;
        while let Some(quote) = tokens.open_quote() {
            let unterminated = format!(
                "unterminated quote: the value opened with {quote} on line {n} is never closed"
            );
            if !multiline {
                return Err(err(n, format!("{unterminated} on that line")));
            }
            let Some((m, more)) = lines.next_line()? else {
                return Err(err(n, format!("{unterminated} before the end of the file")));
            };
            tokens.feed(more).map_err(|e| {
                err(
                    m,
                    format!(
                        "{e} (in the row of line {n}, whose quoted value spans lines: is a \
                                closing quote missing?)"
                    ),
                )
            })?;
        }
        return Ok(Some((n, tokens.finish())));
    }
}

/// Takes one word, quoted (`'…'` or `"…"`, with backslash escapes) or bare (up to whitespace
/// or `{`), from the start of `text`; returns it and the rest.
fn take_word(text: &str) -> Result<(String, &str), String> {
    let text = text.trim_start();
    let Some(quote) = text.chars().next().filter(|&c| c == '\'' || c == '"') else {
        let end = text.find(|c: char| c.is_whitespace() || c == '{').unwrap_or(text.len());
        return Ok((text[..end].to_string(), &text[end..]));
    };
    let mut word = String::new();
    let mut chars = text.char_indices().skip(1);
    while let Some((i, c)) = chars.next() {
        if c == '\\' {
            push_escape(&mut word, chars.next().map(|(_, e)| e));
        } else if c == quote {
            return Ok((word, &text[i + c.len_utf8()..]));
        } else {
            word.push(c);
        }
    }
    Err(format!("unterminated quote in '{}'", preview(text)))
}

/// Appends what backslash escape `\<c>` stands for: `\n`, `\r`, `\t`, `\\`, `\'`, `\"`, `\%`;
/// any other `\<c>` is kept as written.
fn push_escape(out: &mut String, c: Option<char>) {
    match c {
        Some('n') => out.push('\n'),
        Some('r') => out.push('\r'),
        Some('t') => out.push('\t'),
        Some(c @ ('\\' | '\'' | '"' | '%')) => out.push(c),
        Some(c) => {
            out.push('\\');
            out.push(c);
        }
        None => out.push('\\'),
    }
}

/// One comma-separated value of a row: its text (unquoted and unescaped) and whether it was
/// quoted (a quoted `'?'` is the text `?`, not a missing value).
#[derive(Debug, Clone, PartialEq)]
struct Token {
    text: String,
    quoted: bool,
}

/// Splits a row into values, fed a line at a time so that a quoted value may span lines.
///
/// Values are separated by `,`; whitespace around a value is dropped; a value starting with `'`
/// or `"` is quoted up to the same unescaped quote (see [`push_escape`]); an unquoted `%` starts
/// a comment to the end of the line.
#[derive(Debug, Default)]
struct Tokenizer {
    tokens: Vec<Token>,
    current: String,
    /// The quote the current value is open with.
    quote: Option<char>,
    /// The current value was quoted.
    quoted: bool,
    /// The current value's closing quote is behind: only whitespace and `,` may follow.
    closed: bool,
}

impl Tokenizer {
    /// Adds one line; inside an open quote its line break becomes part of the value.
    fn feed(&mut self, line: &str) -> Result<(), String> {
        let mut chars = line.chars();
        while let Some(c) = chars.next() {
            if let Some(quote) = self.quote {
                if c == '\\' {
                    push_escape(&mut self.current, chars.next());
                } else if c == quote {
                    self.quote = None;
                    self.closed = true;
                } else {
                    self.current.push(c);
                }
                continue;
            }
            match c {
                ',' => self.end_value(),
                '%' => break,
                c if c.is_whitespace() => {
                    if !self.closed && !self.current.is_empty() {
                        self.current.push(c);
                    }
                }
                _ if self.closed => {
                    return Err(format!(
                        "unexpected '{c}' after a quoted value (expected ',' before the next value)"
                    ));
                }
                '\'' | '"' if self.current.is_empty() && !self.quoted => {
                    self.quote = Some(c);
                    self.quoted = true;
                }
                _ => self.current.push(c),
            }
        }
        if self.quote.is_some() {
            self.current.push('\n');
        }
        Ok(())
    }

    /// The quote a value is still open with at the end of the lines fed so far.
    fn open_quote(&self) -> Option<char> {
        self.quote
    }

    fn end_value(&mut self) {
        let mut text = std::mem::take(&mut self.current);
        if !self.quoted {
            text.truncate(text.trim_end().len());
        }
        self.tokens.push(Token { text, quoted: self.quoted });
        self.quoted = false;
        self.closed = false;
    }

    /// The values of the row.
    fn finish(mut self) -> Vec<Token> {
        self.end_value();
        self.tokens
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sources::ts::TsSource;
    use crate::sources::ts::tests::{assert_objects, basic_motions, object, read_all, write};

    /// Checks that `text` fails at `line` with a message containing `needle`.
    fn fails_at(text: &str, line: u64, needle: &str) {
        let (_dir, path) = write("x_TRAIN.arff", text);
        let message = match ArffSource::open(&path, &ImportOptions::default()) {
            Ok(_) => panic!("opened, but should fail: {text}"),
            Err(e) => e.to_string(),
        };
        let at = format!("{}:{line}: ", path.display());
        assert!(message.starts_with(&at), "'{message}' does not start with '{at}'");
        assert!(message.contains(needle), "'{message}' does not say '{needle}'");
    }

    const RELATIONAL: &str = "@relation x\n@attribute rel relational\n@attribute t0 numeric\n\
                              @attribute t1 numeric\n@end rel\n@attribute class {a,b}\n@data\n";
    const FLAT: &str = "@relation x\n@attribute t0 numeric\n@attribute t1 real\n\
                        @attribute class {a,b}\n@data\n";

    #[test]
    fn reads_relational_with_missing_values_and_variable_lengths() {
        let text = "% UEA style, with comments\n@RELATION 'demo set'\n\n\
                    @attribute \"the series\" RELATIONAL\n  @attribute t0 numeric\n\
                    @attribute t1 REAL\n@attribute t2 integer % a comment\n\
                    @end \"the series\"\n@attribute 'class' {'up',\"do\\\"wn\"}\n@data\n\
                    '1,2,3\\n4,?,6',up\n\
                    % a comment among the rows\n\
                    \"7,8,?\\n9,?,?\", 'do\\\"wn'\r\n\
                    '?,1.5,?\n 2, 3 , NaN\n',up\n";
        let (_dir, path) = write("Demo_TEST.arff", text);
        let mut source = ArffSource::open(&path, &ImportOptions::default()).expect("opens");
        let names: Vec<&str> = source.sensors().iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["dim_0", "dim_1"]);
        assert_eq!(source.object_count(), Some(3));
        assert_eq!(source.origin(), format!("arff file {}", path.display()));
        let nan = f64::NAN;
        let test = Some(Split::Test);
        assert_objects(
            &read_all(&mut source),
            &[
                object("0", "up", test, &[0.0, 1.0, 2.0], &[&[1.0, 2.0, 3.0], &[4.0, nan, 6.0]]),
                object("1", "do\"wn", test, &[0.0, 1.0], &[&[7.0, 8.0], &[9.0, nan]]),
                object("2", "up", test, &[0.0, 1.0], &[&[nan, 1.5], &[2.0, 3.0]]),
            ],
        );
        assert!(source.next_object().expect("end").is_none());
    }

    #[test]
    fn reads_flat_univariate() {
        let text = "@relation x\n@attribute t0 numeric\n@attribute t1 numeric\n\
                    @attribute t2 numeric\n@attribute target {1,2}\n@data\n1,2,3,1\n4,?,?,2\n";
        let (_dir, path) = write("x.arff", text);
        let mut source = ArffSource::open(&path, &ImportOptions::default()).expect("opens");
        assert_eq!(source.sensors(), [SensorMeta::continuous("value")]);
        assert_objects(
            &read_all(&mut source),
            &[
                object("0", "1", None, &[0.0, 1.0, 2.0], &[&[1.0, 2.0, 3.0]]),
                object("1", "2", None, &[0.0], &[&[4.0]]),
            ],
        );
    }

    #[test]
    fn a_missing_class_is_an_unknown_label_only_when_labels_are_optional() {
        let text = format!("{FLAT}1,2,?\n3,4,b\n");
        let (_dir, path) = write("new.arff", &text);
        let options = ImportOptions { label_optional: true, ..ImportOptions::default() };
        let objects = read_all(&mut ArffSource::open(&path, &options).expect("opens"));
        let labels: Vec<&str> = objects.iter().map(|o| o.label.as_str()).collect();
        assert_eq!(labels, ["", "b"]);
        fails_at(&text, 6, "the class value ('class') is missing");
    }

    #[test]
    fn the_class_is_the_last_nominal_attribute_when_none_is_named_class() {
        let text = "@relation x\n@attribute activity {a,b}\n@attribute t0 numeric\n@data\nb,5\n";
        let (_dir, path) = write("x.arff", text);
        let mut source = ArffSource::open(&path, &ImportOptions::default()).expect("opens");
        assert_objects(&read_all(&mut source), &[object("0", "b", None, &[0.0], &[&[5.0]])]);
    }

    #[test]
    fn basic_motions_shape_matches_ts() {
        let (ts, arff) = basic_motions("\n");
        let (_a, ts_path) = write("BasicMotions_TEST.ts", &ts);
        let (_b, arff_path) = write("BasicMotions_TEST.arff", &arff);
        let options = ImportOptions::default();
        let mut from_arff = ArffSource::open(&arff_path, &options).expect("arff opens");
        let mut from_ts = TsSource::open(&ts_path, &options).expect("ts opens");
        assert_eq!(from_arff.sensors(), from_ts.sensors());
        let objects = read_all(&mut from_arff);
        assert_eq!(objects.len(), 3);
        assert!(objects.iter().all(|o| o.split == Some(Split::Test) && o.len() == 4));
        assert_eq!(objects, read_all(&mut from_ts));
    }

    #[test]
    fn refuses_a_missing_data_line() {
        fails_at(
            "@relation x\n@attribute t0 numeric\n@attribute class {a}\n",
            3,
            "without an @data",
        );
        fails_at("@relation x\n@attribute class {a}\n1,a\n", 3, "data before the @data line");
    }

    #[test]
    fn refuses_a_row_with_the_wrong_number_of_values() {
        fails_at(
            &format!("{FLAT}1,2,a\n1,a\n"),
            7,
            "expected 3 values separated by ',' (one per @attribute), found 2",
        );
        fails_at(&format!("{FLAT}1,2,a,\n"), 6, "found 4");
        fails_at(
            &format!("{RELATIONAL}'1,2\\n3',a\n"),
            8,
            "dimension 1 of the relational value has 1 values, expected 2",
        );
        fails_at(&format!("{RELATIONAL}'1,2\\n3,4',a\n'1,2',b\n"), 9, "expected 2 dimensions");
    }

    #[test]
    fn refuses_a_non_numeric_value() {
        fails_at(&format!("{FLAT}1,2,a\n1,x,b\n"), 7, "attribute 't1': 'x' is not a number");
        fails_at(&format!("{FLAT}1,inf,b\n"), 6, "'inf' is infinite");
        fails_at(
            &format!("{RELATIONAL}'1,2\\n3,y',a\n"),
            8,
            "dimension 1, value 2: 'y' is not a number",
        );
    }

    #[test]
    fn refuses_an_unterminated_quote() {
        fails_at(&format!("{FLAT}'1,2,a\n3,4,b\n"), 6, "unterminated quote");
        fails_at(
            &format!("{RELATIONAL}'1,2\\n3,4',a\n'1,2\\n3,4,b\n"),
            9,
            "before the end of the file",
        );
        fails_at("@relation x\n@attribute 'name numeric\n@data\n", 2, "unterminated quote");
        fails_at("@relation x\n@attribute c {'a,b}\n@data\n", 2, "unterminated quote");
    }

    #[test]
    fn refuses_an_undeclared_class_value() {
        fails_at(
            &format!("{FLAT}1,2,a\n1,2,c\n"),
            7,
            "class value 'c' is not among the values attribute 'class' declares ({a,b})",
        );
        fails_at(&format!("{FLAT}1,2,?\n"), 6, "is missing");
    }

    #[test]
    fn refuses_a_relational_attribute_with_non_numeric_inner_attributes() {
        let text = "@relation x\n@attribute rel relational\n@attribute t0 numeric\n\
                    @attribute t1 {u,v}\n@end rel\n@attribute class {a,b}\n@data\n";
        fails_at(text, 4, "inner attribute 't1' of relational attribute 'rel' is nominal");
        let text = "@relation x\n@attribute rel relational\n@attribute s string\n@end rel\n";
        fails_at(text, 3, "is string");
    }

    #[test]
    fn refuses_sparse_rows_dates_strings_and_files_without_a_class() {
        fails_at(&format!("{FLAT}{{0 1, 2 a}}\n"), 6, "sparse rows");
        fails_at(
            "@relation x\n@attribute when date 'yyyy'\n@data\n",
            2,
            "date attributes are not supported",
        );
        fails_at("@relation x\n@attribute s string\n@attribute class {a}\n@data\n", 2, "is string");
        fails_at("@relation x\n@attribute t0 numeric\n@data\n1\n", 3, "no nominal class attribute");
        fails_at(
            "@relation x\n@attribute t0 numeric\n@attribute class numeric\n@data\n",
            3,
            "needs a nominal class",
        );
        fails_at(
            "@relation x\n@attribute rel relational\n@attribute t0 numeric\n@data\n",
            4,
            "has no @end",
        );
        fails_at(&format!("{FLAT}?,?,a\n"), 6, "no readings");
        fails_at(&format!("{FLAT}\n"), 5, "no data rows");
        fails_at("@relation x\n@weights w\n@data\n", 2, "unknown keyword '@weights'");
    }

    #[test]
    fn refuses_discrete_declarations() {
        let (_dir, path) = write("x.arff", &format!("{FLAT}1,2,a\n"));
        let mut options = ImportOptions::default();
        options.discrete.push(crate::sources::DiscreteDeclaration::parse("value").expect("parses"));
        let message =
            ArffSource::open(&path, &options).map(|_| ()).expect_err("refused").to_string();
        assert!(message.contains("--discrete is not supported for ARFF files"), "{message}");
    }

    #[test]
    fn tokenizer_reads_quotes_escapes_and_comments() {
        let mut t = Tokenizer::default();
        t.feed(" a b , 'c,\\'d' ,\"e\\\\\",? % comment, ignored").expect("feeds");
        let got: Vec<(String, bool)> = t.finish().into_iter().map(|t| (t.text, t.quoted)).collect();
        let want = [("a b", false), ("c,'d", true), ("e\\", true), ("?", false)];
        assert_eq!(got, want.map(|(s, q)| (s.to_string(), q)));
        let mut t = Tokenizer::default();
        assert!(t.feed("'a' b").is_err());
    }
}
