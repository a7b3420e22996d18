//! Where an imported recording came from: the `drivebench.import` MCAP
//! metadata record (`docs/import.md`).

use std::collections::BTreeMap;

use super::{Report, Source, Tally};

/// The metadata record's name.
pub const META_IMPORT: &str = "drivebench.import";

/// The file name of a path as given (no directories: the provenance of a
/// recording does not depend on where the log was on the importer's disk).
fn base_name(p: &str) -> String {
    std::path::Path::new(p)
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.to_string())
}

/// FNV-1a 64 of some bytes, hex: the `*_fnv1a64` entries name their hash.
fn fnv1a_hex(bytes: &[u8]) -> String {
    hex(crate::util::fnv::fnv1a(bytes.iter().copied()))
}

fn hex(h: u64) -> String {
    format!("{h:016x}")
}

/// The `drivebench.import` record of an imported recording: tool
/// version, the log's name, size and FNV-1a 64 hash (`log`, tallied as it
/// was read), the mapping verbatim, the DBC's name and hash, and the
/// import report (text and JSON).
pub fn record(src: &Source, log: &Tally, report: &Report) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        m.insert(k.to_string(), v);
    };
    put("tool", format!("drivebench {}", env!("CARGO_PKG_VERSION")));
    put("source_file", base_name(src.log_name));
    put("source_bytes", log.bytes.to_string());
    put("source_fnv1a64", hex(log.fnv1a64));
    put("mapping_file", base_name(src.mapping_name));
    put("mapping_toml", src.mapping_text.to_string());
    if let Some((name, text)) = src.dbc {
        put("dbc_file", base_name(name));
        put("dbc_fnv1a64", fnv1a_hex(text.as_bytes()));
    }
    put("report", report.to_string());
    put(
        "report_json",
        serde_json::to_string(report).unwrap_or_default(),
    );
    m
}
