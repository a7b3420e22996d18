//! The examples in `docs/` are real: each parses with the code it documents.

use std::path::Path;

use crate::cli;

fn doc(name: &str) -> String {
    std::fs::read_to_string(cli::repo().join("docs").join(name)).unwrap()
}

/// The first fenced block of `lang` in a document.
fn first_block(text: &str, lang: &str) -> String {
    let fence = format!("```{lang}\n");
    let start = text.find(&fence).expect("a fenced example") + fence.len();
    let end = start + text[start..].find("```").expect("closed");
    text[start..end].to_string()
}

#[test]
fn the_scenario_format_example_is_a_valid_scenario() {
    let example = first_block(&doc("scenario-format.md"), "toml");
    let sc =
        drivebench::synth::scenario::Scenario::from_toml_str(&example, Path::new("example.toml"))
            .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(sc.file.duration_s, 8.0);
    assert_eq!(sc.file.load_kg, 200.0);
}

#[test]
fn the_tolerances_example_is_a_valid_tolerance_file() {
    let example = first_block(&doc("tolerances.md"), "toml");
    let dir = cli::TempDir::new("doc-tol");
    let file = dir.join("tolerances.toml");
    std::fs::write(&file, &example).unwrap();
    let t = drivebench::golden::compare::Tolerances::load(&file);
    let t = t.unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(t.fields.len(), 3, "{t:?}");
}
