//! Corpus entries synthesised at check time: an entry that names a
//! `scenario` instead of a stored recording (`scenarios/NAME.toml`) is
//! gated on the recording `drivebench synth` makes from it, which is never
//! committed. Long ordinary drives cost a few hundred bytes of scenario
//! instead of about 85 KB of MCAP per simulated second.
//!
//! The recording is made once and kept in a cache,
//! `ROOT/target/drivebench-synth/KEY/NAME.mcap` (named as the entry, which
//! is what a trace header records), where KEY is FNV-1a 64 of
//! everything its bytes depend on: the synthesis version (the plant, driver,
//! sensor, synth, scenario-parser and MCAP-writer sources and the locked
//! dependency versions, `DRIVEBENCH_SYNTH_VERSION` from `build.rs`) and the
//! parsed scenario with its vehicle and profile. Synthesis is deterministic
//! (the plant uses the pure-Rust `libm`), so a cached file is the file a
//! fresh synthesis would write; a change to any input is a new KEY, and the
//! golden's recording hash then says whether the bytes moved ("the
//! recording changed", as for a stored one).

use std::path::{Path, PathBuf};

use crate::synth::scenario::Scenario;
use crate::util::config::ConfigError;
use crate::util::fnv::fnv1a;

/// What a synthesised recording's bytes depend on besides its scenario.
pub const SYNTH_VERSION: &str = env!("DRIVEBENCH_SYNTH_VERSION");

/// The cache directory under a corpus root.
pub const CACHE_DIR: &str = "target/drivebench-synth";

/// Whether `recording` is a drive of the synthesis cache (a path with
/// [`CACHE_DIR`] in it), i.e. made from its scenario at check time.
pub fn is_cached(recording: &Path) -> bool {
    let cache: Vec<_> = Path::new(CACHE_DIR).components().collect();
    let parts: Vec<_> = recording.components().collect();
    parts.windows(cache.len()).any(|w| w == cache.as_slice())
}

/// The cache key of a parsed scenario: FNV-1a 64 of the synthesis version
/// and the scenario's full parsed form (file, text, vehicle, profile).
pub fn key(sc: &Scenario) -> String {
    let text = format!("{SYNTH_VERSION}\0{sc:?}");
    format!("{:016x}", fnv1a(text.bytes()))
}

/// The recording of entry `name` made from `scenario` (a path under
/// `root`), synthesised now unless the cache holds it. Errors name the
/// scenario file (a scenario that does not parse or run) or the cache file
/// (one that cannot be written).
pub fn recording(root: &Path, name: &str, scenario: &Path) -> Result<PathBuf, ConfigError> {
    let sc = Scenario::load(scenario)?;
    let dir = root.join(CACHE_DIR).join(key(&sc));
    let file = dir.join(format!("{name}.mcap"));
    if file.is_file() {
        return Ok(file);
    }
    // streamed into the file as it is made (constant memory, as `synth`);
    // concurrent checks may both write it: the same bytes, each atomically
    let mut failed: Option<String> = None;
    let written = crate::util::atomic_file::write_atomic_with(&file, |f| {
        let mut out = std::io::BufWriter::with_capacity(1 << 20, f);
        let made =
            crate::synth::synthesise_mcap_to(&sc, sc.file.seed, None, |_| {}, scenario, &mut out);
        let message = match made {
            Ok(Ok(())) => return std::io::Write::flush(&mut out),
            Ok(Err(e)) => e.to_string(),
            Err(e) => e.to_string(),
        };
        Err(std::io::Error::other(failed.insert(message).clone()))
    });
    if let Some(message) = failed {
        return Err(ConfigError::invalid(scenario, "synthesis", message));
    }
    written.map_err(|e| ConfigError::invalid(&file, "cache", format!("cannot write: {e}")))?;
    Ok(file)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cache_file_is_known_by_its_directory() {
        assert!(is_cached(Path::new(
            "/c/target/drivebench-synth/0123abcd/ece15_urban.mcap"
        )));
        assert!(is_cached(Path::new("target/drivebench-synth/k/x.mcap")));
        assert!(!is_cached(Path::new("/c/recordings/ece15_urban.mcap")));
        // a name that only contains the words is not the cache
        assert!(!is_cached(Path::new("/c/target-drivebench-synth/x.mcap")));
        assert!(!is_cached(Path::new("/c/drivebench-synth/x.mcap")));
    }
}
