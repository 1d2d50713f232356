//! Generates `link::sitl`, the simulator link's own MAVLink dialect (`dialect/sitl.xml`), with
//! the mavlink crate's own generator.

use std::path::PathBuf;
use std::process::ExitCode;

fn main() -> ExitCode {
    let xml = PathBuf::from("dialect/sitl.xml");
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    match mavlink_bindgen::generate(mavlink_bindgen::XmlDefinitions::Files(vec![&xml]), &out) {
        Ok(result) => {
            mavlink_bindgen::emit_cargo_build_messages(&result);
            // A `mod` in an `include!`d file is looked up beside that file: the generated
            // module keeps its inner attributes.
            if let Err(e) = std::fs::write(out.join("sitl_mod.rs"), "pub mod sitl;\n") {
                eprintln!("link/build.rs: {}: {e}", out.display());
                return ExitCode::FAILURE;
            }
            println!("cargo:rerun-if-changed=build.rs");
            // The generated code's optional derives name features link does not have.
            println!(
                "cargo::rustc-check-cfg=cfg(feature, values(\"serde\", \"arbitrary\", \"ts-rs\"))"
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("link/build.rs: {}: {e}", xml.display());
            ExitCode::FAILURE
        }
    }
}
