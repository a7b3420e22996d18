//! A log imported from its files (`drivebench import`, `add --mapping`):
//! the log, its mapping and DBC read, imported, and the recording's MCAP
//! bytes read back by the strict reader before anyone writes them.

use std::path::Path;

use crate::import::{import, Inputs, Report};
use crate::recording::{from_mcap_bytes, to_mcap_bytes};
use crate::util::error_text::error_chain;

fn read(p: &Path) -> Result<Vec<u8>, String> {
    std::fs::read(p).map_err(|e| format!("{}: {e}", p.display()))
}

fn read_text(p: &Path) -> Result<String, String> {
    String::from_utf8(read(p)?).map_err(|_| format!("{}: not UTF-8 text", p.display()))
}

/// Imports a log into the MCAP bytes of a recording that the strict
/// reader has read back (`out` labels the reader's errors); with the
/// report. Nothing is written.
pub fn import_bytes(
    log: &Path,
    mapping: &Path,
    dbc: Option<&Path>,
    out: &Path,
) -> Result<(Vec<u8>, Report), String> {
    let log_bytes = read(log)?;
    let mapping_text = read_text(mapping)?;
    let dbc_text = dbc.map(read_text).transpose()?;
    let log_name = log.display().to_string();
    let mapping_name = mapping.display().to_string();
    let dbc_name = dbc.map(|d| d.display().to_string());
    let imported = import(&Inputs {
        log_name: &log_name,
        log: &log_bytes,
        mapping_name: &mapping_name,
        mapping_text: &mapping_text,
        dbc: dbc_name.as_deref().zip(dbc_text.as_deref()),
    })
    .map_err(|e| error_chain(&e))?;
    let bytes = to_mcap_bytes(&imported.recording, out).map_err(|e| error_chain(&e))?;
    // the strict reader must take what we write, and give it back
    let back = from_mcap_bytes(&bytes, out).map_err(|e| error_chain(&e))?;
    if back != imported.recording {
        return Err(format!(
            "{}: the recording read back differs from the one imported (a drivebench bug)",
            out.display()
        ));
    }
    Ok((bytes, imported.report))
}
