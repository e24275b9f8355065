//! The key reference `docs/problem-files.md` and the schema `docs/problem-file.schema.json`
//! are generated from the loader's types; these tests fail when either is stale, and when
//! a key has no documentation to render.

use std::path::PathBuf;

use hexa_sim::schema::{file_schema, key_reference};
use serde_json::Value;

fn docs(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../docs")
        .join(name)
}

fn assert_current(name: &str, generated: &str, flag: &str) {
    let path = docs(name);
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "{} is stale: regenerate it with `cargo run -p hexa-mpc -- schema{flag} > docs/{name}`",
        path.display()
    );
}

#[test]
fn the_key_reference_is_current() {
    assert_current("problem-files.md", &key_reference(), " --markdown");
}

#[test]
fn the_schema_file_is_current() {
    let text = serde_json::to_string_pretty(&file_schema()).unwrap() + "\n";
    assert_current("problem-file.schema.json", &text, "");
}

/// Every key of every table says what it is; an undocumented field would render as an
/// empty cell.
#[test]
fn every_key_is_documented() {
    let schema = file_schema();
    let mut tables = vec![("(top level)".to_string(), &schema)];
    for (name, def) in schema["$defs"].as_object().unwrap() {
        tables.push((name.clone(), def));
    }
    let mut missing = Vec::new();
    let mut keys = 0;
    for (name, table) in tables {
        for (key, p) in table["properties"].as_object().into_iter().flatten() {
            keys += 1;
            if p.get("description")
                .and_then(Value::as_str)
                .is_none_or(str::is_empty)
            {
                missing.push(format!("{name}.{key}"));
            }
        }
    }
    assert!(
        missing.is_empty(),
        "keys without documentation: {missing:?}"
    );
    // The format has well over a hundred keys; a schema with few has lost its tables.
    assert!(keys > 120, "only {keys} keys in the schema");
}

/// Every table the reference renders has a section, and every key a row: a key read by
/// the loader cannot be left out of the page.
#[test]
fn every_key_has_a_row() {
    let page = key_reference();
    let schema = file_schema();
    for (name, def) in schema["$defs"].as_object().unwrap() {
        for key in def["properties"]
            .as_object()
            .into_iter()
            .flatten()
            .map(|(k, _)| k)
        {
            assert!(
                page.contains(&format!("| `{key}` |")),
                "{name}.{key} has no row"
            );
        }
    }
    for section in [
        "## `[vehicle]`",
        "## `[controller]`",
        "## `[[events]]`",
        "## `[sensors.imu]`",
    ] {
        assert!(page.contains(section), "no section {section}");
    }
}
