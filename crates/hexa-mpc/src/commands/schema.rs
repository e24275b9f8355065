//! The `schema` command: the problem files' JSON schema and key reference.

use anyhow::Result;
use clap::Args;

#[derive(Args)]
pub struct SchemaArgs {
    /// Print the key reference (docs/problem-files.md) instead of the JSON Schema.
    #[arg(long)]
    markdown: bool,
}

/// `hexa-mpc schema`: the problem-file format, as a JSON Schema or as the key reference.
pub fn schema(a: &SchemaArgs) -> Result<()> {
    if a.markdown {
        print!("{}", hexa_sim::schema::key_reference());
    } else {
        println!(
            "{}",
            serde_json::to_string_pretty(&hexa_sim::schema::file_schema())?
        );
    }
    Ok(())
}
