//! The ordinary drives of `scenarios/` (issue 12, part 6): every file
//! parses, is described in `scenarios/README.md`, and synthesises (a 2 s
//! prefix, so the test stays quick in debug builds; the full drives are
//! synthesised by the corpus at check time).

use std::path::{Path, PathBuf};

use drivebench::synth::scenario::Scenario;
use drivebench::synth::synthesise;

fn scenario_files() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir("scenarios")
        .expect("scenarios/")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

#[test]
fn every_scenario_parses_is_documented_and_synthesises() {
    let files = scenario_files();
    assert!(files.len() >= 9, "{files:?}");
    let readme = std::fs::read_to_string("scenarios/README.md").expect("README");
    let mut total_s = 0.0;
    for f in &files {
        let mut sc = Scenario::load(f).unwrap_or_else(|e| panic!("{e}"));
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        assert!(readme.contains(&name), "{name} not in scenarios/README.md");
        total_s += sc.file.duration_s;
        sc.file.duration_s = sc.file.duration_s.min(2.0);
        let rec = synthesise(&sc, sc.file.seed, None, |_| {}).unwrap_or_else(|e| panic!("{e}"));
        assert!(!rec.channels.is_empty(), "{name}");
    }
    eprintln!("{} scenarios, {total_s} s simulated in all", files.len());
}

#[test]
fn the_mixed_drive_is_at_least_ten_minutes_with_hills_both_ways() {
    let sc = Scenario::load(Path::new("scenarios/mixed_10min.toml")).unwrap();
    assert!(sc.file.duration_s >= 600.0);
    let road = sc.road().expect("hills");
    let angles: Vec<f64> = road.segments().map(|s| s.1).collect();
    assert!(angles.iter().any(|&a| a > 0.0) && angles.iter().any(|&a| a < 0.0));
}
