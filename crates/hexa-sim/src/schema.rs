//! The problem-file format as data: a JSON Schema generated from the types the loader
//! reads files into (so editors that check TOML against a schema complete and check
//! problem files), and the key reference of `docs/problem-files.md` rendered from it.
//! The loader's checks remain the authority on what a file may say; the schema carries
//! the keys, their types, defaults and documentation.

use std::collections::BTreeMap;
use std::fmt::Write;

use serde_json::{Map, Value};

use crate::problem::File;

/// The JSON Schema (draft 2020-12) of problem files.
///
/// # Panics
/// Never: a schemars schema always serialises to JSON.
#[must_use]
pub fn file_schema() -> Value {
    let mut schema = schemars::schema_for!(File);
    schema.insert("title".into(), "hexa-mpc problem file".into());
    let mut value = serde_json::to_value(schema).expect("a schema is JSON");
    drop_null(&mut value);
    value
}

/// Removes the `null` alternative schemars gives an `Option`: TOML has no null, and a
/// file leaves an optional value out by leaving out its key.
fn drop_null(v: &mut Value) {
    let Value::Object(map) = v else {
        if let Value::Array(items) = v {
            items.iter_mut().for_each(drop_null);
        }
        return;
    };
    if let Some(Value::Array(types)) = map.get_mut("type") {
        types.retain(|t| t != "null");
        if types.len() == 1 {
            let only = types.remove(0);
            map.insert("type".into(), only);
        }
    }
    if let Some(Value::Array(alternatives)) = map.get_mut("anyOf") {
        alternatives.retain(|a| a.get("type").is_none_or(|t| t != "null"));
        if alternatives.len() == 1 {
            if let Some(Value::Object(only)) = alternatives.pop() {
                map.remove("anyOf");
                for (k, x) in only {
                    map.entry(k).or_insert(x);
                }
            }
        }
    }
    map.values_mut().for_each(drop_null);
}

/// The order the reference presents the top-level keys in: the order a problem file is
/// usually written in. Every top-level key of the schema must be here.
const TOP_LEVEL: [&str; 11] = [
    "name",
    "vehicle",
    "sim",
    "trajectory",
    "initial",
    "controller",
    "disturbance",
    "events",
    "sensors",
    "estimator",
    "sweep",
];

/// What the reference says before the tables.
const PREAMBLE: &str = "\
# Problem files: the key reference

A problem file is TOML. It describes a flight: the vehicle, the simulation, the
trajectory, the start, the controller, the disturbances and events, and optionally sensors,
an estimator and the ranges of a Monte Carlo sweep. Only `[sim]` and `[trajectory]` are
required; every other key has the default given here.

Unknown keys are errors, and so is a key the chosen trajectory kind does not read. Every
value is checked when the file is read (`hexa-mpc check FILE`); an error names the file,
the key and its line. Units are SI: m, s, rad, N, kg; rates in Hz.

This page is generated from the types the loader reads (`hexa-mpc schema --markdown`),
and a test fails when it is stale. The same information as a JSON Schema is
[`problem-file.schema.json`](problem-file.schema.json) (`hexa-mpc schema`): point an
editor that checks TOML against a schema at it (with taplo or Even Better TOML, a
`#:schema ../docs/problem-file.schema.json` first line, or an entry in `.taplo.toml`) to
complete keys and see these descriptions while writing a file.
";

/// The key reference of `docs/problem-files.md`: every table, every key with its type,
/// default and meaning (units and ranges are in the meaning).
///
/// # Panics
/// If the schema has a top-level key `TOP_LEVEL` does not order (a test renders it).
#[must_use]
pub fn key_reference() -> String {
    let schema = file_schema();
    let defs = schema["$defs"].as_object().cloned().unwrap_or_default();
    let root = schema.as_object().cloned().unwrap_or_default();
    let props = root["properties"].as_object().cloned().unwrap_or_default();
    for key in props.keys() {
        assert!(
            TOP_LEVEL.contains(&key.as_str()),
            "top-level key {key} has no place in the reference"
        );
    }
    let required: Vec<&str> = root["required"]
        .as_array()
        .map(|r| r.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    let r = Renderer { defs: &defs };

    // Where each table type is used: a type used at several paths is described once.
    let mut tables: Vec<(String, String, &Map<String, Value>)> = Vec::new();
    let mut uses: BTreeMap<String, Vec<String>> = BTreeMap::new();
    let mut scalars = Vec::new();
    for key in TOP_LEVEL {
        let Some(p) = props.get(key).and_then(Value::as_object) else {
            continue;
        };
        match r.table_of(p) {
            Some((def, array)) => {
                let path = if array {
                    format!("[[{key}]]")
                } else {
                    format!("[{key}]")
                };
                r.collect(&path, (def, array), p, &mut tables, &mut uses);
            }
            None => scalars.push((key, p)),
        }
    }

    let mut out = String::from(PREAMBLE);
    out.push_str("\n## Top level\n\n");
    out.push_str(HEADER);
    for (key, p) in &scalars {
        r.row(&mut out, key, p, required.contains(key));
    }
    for (key, p) in TOP_LEVEL
        .iter()
        .filter_map(|k| props.get(*k).map(|p| (k, p)))
    {
        if let Some(p) = p.as_object().filter(|p| r.table_of(p).is_some()) {
            r.row(&mut out, key, p, required.contains(key));
        }
    }
    let mut done = Vec::new();
    for (def_name, _, _) in &tables {
        if done.contains(def_name) {
            continue;
        }
        done.push(def_name.clone());
        let paths = &uses[def_name];
        let title: Vec<String> = paths.iter().map(|p| format!("`{p}`")).collect();
        let _ = writeln!(out, "\n## {}\n", title.join(", "));
        let mut said = Vec::new();
        for (d, p, f) in &tables {
            if d == def_name {
                if let Some(text) = description(f) {
                    if !said.contains(&text) {
                        let _ = writeln!(out, "{}{text}", prefix(paths.len(), p));
                        said.push(text);
                    }
                }
            }
        }
        let def = &defs[def_name];
        if let Some(text) = description(def.as_object().unwrap_or(&Map::new())) {
            if !said.contains(&text) {
                let _ = writeln!(out, "{text}");
            }
        }
        out.push('\n');
        out.push_str(HEADER);
        let required: Vec<&str> = def["required"]
            .as_array()
            .map(|r| r.iter().filter_map(Value::as_str).collect())
            .unwrap_or_default();
        for (key, p) in def["properties"].as_object().into_iter().flatten() {
            if let Some(p) = p.as_object() {
                r.row(&mut out, key, p, required.contains(&key.as_str()));
            }
        }
    }
    out
}

const HEADER: &str = "| key | type | default | meaning |\n|---|---|---|---|\n";

fn prefix(n: usize, path: &str) -> String {
    if n > 1 {
        format!("`{path}`: ")
    } else {
        String::new()
    }
}

/// A schema's description on one line, with `|` escaped for a table cell.
fn description(s: &Map<String, Value>) -> Option<String> {
    let text = s.get("description")?.as_str()?;
    Some(
        text.split_whitespace()
            .collect::<Vec<_>>()
            .join(" ")
            .replace('|', "\\|"),
    )
}

struct Renderer<'a> {
    defs: &'a Map<String, Value>,
}

impl Renderer<'_> {
    fn resolve<'s>(
        &'s self,
        s: &'s Map<String, Value>,
    ) -> (&'s Map<String, Value>, Option<&'s str>) {
        match s.get("$ref").and_then(Value::as_str) {
            Some(r) => {
                let name = r.trim_start_matches("#/$defs/");
                match self.defs.get(name).and_then(Value::as_object) {
                    Some(d) => (d, Some(name)),
                    None => (s, None),
                }
            }
            None => (s, None),
        }
    }

    /// The table type a key holds (and whether as an array of tables), if it holds one.
    fn table_of(&self, s: &Map<String, Value>) -> Option<(String, bool)> {
        let (target, array) = match s.get("items").and_then(Value::as_object) {
            Some(items) if s.get("type").and_then(Value::as_str) == Some("array") => (items, true),
            _ => (s, false),
        };
        let (d, name) = self.resolve(target);
        let is_table = d.get("type").and_then(Value::as_str) == Some("object");
        match name {
            Some(n) if is_table => Some((n.to_string(), array)),
            _ => None,
        }
    }

    fn collect<'s>(
        &'s self,
        path: &str,
        def: (String, bool),
        field: &'s Map<String, Value>,
        tables: &mut Vec<(String, String, &'s Map<String, Value>)>,
        uses: &mut BTreeMap<String, Vec<String>>,
    ) {
        let name = def.0;
        let first = !uses.contains_key(&name);
        uses.entry(name.clone()).or_default().push(path.to_string());
        tables.push((name.clone(), path.to_string(), field));
        if !first {
            return;
        }
        let Some(d) = self.defs.get(&name).and_then(Value::as_object) else {
            return;
        };
        let inner = path
            .trim_start_matches('[')
            .trim_end_matches(']')
            .trim_start_matches('[')
            .trim_end_matches(']');
        for (key, p) in d
            .get("properties")
            .and_then(Value::as_object)
            .into_iter()
            .flatten()
        {
            let Some(p) = p.as_object() else { continue };
            if let Some(t) = self.table_of(p) {
                let sub = if t.1 {
                    format!("[[{inner}.{key}]]")
                } else {
                    format!("[{inner}.{key}]")
                };
                self.collect(&sub, t, p, tables, uses);
            }
        }
    }

    fn row(&self, out: &mut String, key: &str, p: &Map<String, Value>, required: bool) {
        let ty = self.type_name(p);
        let default = if required {
            "required".to_string()
        } else {
            match p.get("default") {
                Some(d) if !d.is_object() => format!("`{}`", toml_value(d)),
                Some(_) => "see its table".to_string(),
                None if self.table_of(p).is_some() => "see its table".to_string(),
                None => "none".to_string(),
            }
        };
        let mut meaning = description(p).unwrap_or_default();
        let (d, _) = self.resolve(p);
        if let Some(variants) = d.get("oneOf").and_then(Value::as_array) {
            for v in variants {
                if let (Some(c), Some(text)) = (
                    v.get("const").and_then(Value::as_str),
                    v.as_object().and_then(description),
                ) {
                    let _ = write!(meaning, " `{c}`: {text}");
                }
            }
        }
        let _ = writeln!(out, "| `{key}` | {ty} | {default} | {} |", meaning.trim());
    }

    fn type_name(&self, p: &Map<String, Value>) -> String {
        if let Some((name, array)) = self.table_of(p) {
            let _ = name;
            return if array { "array of tables" } else { "table" }.to_string();
        }
        let (d, _) = self.resolve(p);
        if let Some(alternatives) = d.get("anyOf").and_then(Value::as_array) {
            let names: Vec<String> = alternatives
                .iter()
                .filter_map(Value::as_object)
                .map(|a| self.type_name(a))
                .collect();
            return names.join(" or ");
        }
        if let Some(variants) = d.get("oneOf").and_then(Value::as_array) {
            let names: Vec<String> = variants
                .iter()
                .filter_map(|v| v.get("const"))
                .map(|c| format!("`{}`", toml_value(c)))
                .collect();
            return names.join(", ");
        }
        if let Some(values) = d.get("enum").and_then(Value::as_array) {
            let names: Vec<String> = values
                .iter()
                .map(|c| format!("`{}`", toml_value(c)))
                .collect();
            return names.join(", ");
        }
        match d.get("type").and_then(Value::as_str) {
            Some("array") => {
                let item = d
                    .get("items")
                    .and_then(Value::as_object)
                    .map_or_else(|| "value".to_string(), |i| self.type_name(i));
                match (d.get("minItems"), d.get("maxItems")) {
                    (Some(a), Some(b)) if a == b => format!("{a} × {item}"),
                    _ => format!("array of {item}"),
                }
            }
            Some(t) => t.to_string(),
            None => "value".to_string(),
        }
    }
}

/// A JSON value written as TOML writes it.
fn toml_value(v: &Value) -> String {
    match v {
        Value::String(s) => format!("{s:?}"),
        Value::Array(items) => {
            let parts: Vec<String> = items.iter().map(toml_value).collect();
            format!("[{}]", parts.join(", "))
        }
        Value::Number(n) => match n.as_f64() {
            Some(x) if n.is_f64() && x == x.trunc() && x.abs() < 1e15 => format!("{x:.1}"),
            _ => n.to_string(),
        },
        other => other.to_string(),
    }
}
