//! The committed header is what cbindgen makes of the sources now: a signature changed
//! without regenerating it fails here. `HEXA_WRITE_HEADER=1` writes it instead.

use std::path::Path;

#[test]
fn the_header_is_up_to_date() {
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(crate_dir.join("cbindgen.toml")).unwrap();
    let mut generated = Vec::new();
    cbindgen::Builder::new()
        .with_crate(crate_dir)
        .with_config(config)
        .generate()
        .expect("cbindgen reads the crate")
        .write(&mut generated);
    let generated = String::from_utf8(generated).unwrap();
    let path = crate_dir.join("include/hexa_mpc.h");
    if std::env::var_os("HEXA_WRITE_HEADER").is_some() {
        std::fs::write(&path, &generated).unwrap();
        return;
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "{} is not what cbindgen generates from the sources: regenerate it with \
         HEXA_WRITE_HEADER=1 cargo test -p hexa-capi --test header",
        path.display()
    );
}
