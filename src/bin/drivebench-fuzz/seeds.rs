//! The seeds of each target: the shipped corpus, plus small seeds derived
//! from it (a recording's first milliseconds, a golden trace's first
//! frames) so that most cases are cheap and the exec rate stays high.

use std::path::Path;

use drivebench::golden::trace_file::{self, trace_hash};
use drivebench::recording::{
    from_mcap_bytes, to_mcap_bytes, to_mcap_bytes_as, Encoding, Recording,
};
use rand::Rng;

use crate::mutate::FuzzRng;
use crate::targets::{candump_seed, csv_log_seed};

/// Recordings the small MCAP seeds are cut from.
const SHORT_RECORDINGS: [&str; 2] = ["locked_25pct", "reversal_25nm_three_mass"];
/// The recording whose golden traces give the small golden seeds.
const SHORT_GOLDEN: &str = "locked_25pct";

/// A target's seeds: small ones for most cases, the shipped files (large)
/// for one case in [`LARGE_ONE_IN`].
pub struct Seeds {
    pub small: Vec<Vec<u8>>,
    pub large: Vec<Vec<u8>>,
}

/// One case in this many starts from a large (shipped, full-size) seed.
pub const LARGE_ONE_IN: u32 = 1000;

impl Seeds {
    /// A seed for the next case.
    pub fn pick(&self, rng: &mut FuzzRng) -> &[u8] {
        if !self.large.is_empty() && (self.small.is_empty() || rng.random_ratio(1, LARGE_ONE_IN)) {
            &self.large[rng.random_range(0..self.large.len())]
        } else {
            &self.small[rng.random_range(0..self.small.len())]
        }
    }

    /// Loads the seeds of `target` from the repository at `root`.
    pub fn load(target: &str, root: &Path) -> std::io::Result<Seeds> {
        let files = |dir: &str, ext: &str| -> std::io::Result<Vec<Vec<u8>>> {
            let mut paths: Vec<_> = std::fs::read_dir(root.join(dir))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == ext))
                .collect();
            paths.sort();
            paths.iter().map(std::fs::read).collect()
        };
        Ok(match target {
            "mcap" => Seeds {
                small: short_recordings(root)?,
                large: files("recordings", "mcap")?,
            },
            "golden" => {
                let mut large = Vec::new();
                for run in files_in_dirs(&root.join("golden"))? {
                    large.push(std::fs::read(run)?);
                }
                Seeds {
                    small: short_traces(root)?,
                    large,
                }
            }
            "calibration" => Seeds {
                small: files("calibrations", "toml")?,
                large: vec![],
            },
            "scenario" => {
                // the corpus' scenarios and the ordinary drives (segmented
                // `[[gradient]]` roads)
                let mut small = files("recordings", "toml")?;
                small.extend(files("scenarios", "toml")?);
                // a scenario that names its vehicle file
                let with_vehicle = [
                    &b"vehicle = \"../data/vehicles/thesis-appendix.toml\"\n"[..],
                    &small[0],
                ]
                .concat();
                small.push(with_vehicle);
                Seeds {
                    small,
                    large: vec![],
                }
            }
            "vehicle" => Seeds {
                small: files("data/vehicles", "toml")?,
                large: vec![],
            },
            "profile" => {
                let mut small = files("recordings/profiles", "csv")?;
                let short: Vec<u8> = String::from_utf8_lossy(&small[0])
                    .lines()
                    .take(8)
                    .flat_map(|l| format!("{l}\n").into_bytes())
                    .collect();
                small.push(short);
                Seeds {
                    small,
                    large: vec![],
                }
            }
            "csv-log" => Seeds {
                small: vec![csv_log_seed(60, 0), csv_log_seed(12, 1)],
                large: vec![csv_log_seed(3000, 2)],
            },
            "import-mapping" => Seeds {
                small: [
                    &include_bytes!("../../../tests/fixtures/import/csv_1ms.toml")[..],
                    include_bytes!("../../../tests/fixtures/import/candump_500us.toml"),
                    include_bytes!("../../../tests/fixtures/import/candump_20ms.toml"),
                ]
                .map(<[u8]>::to_vec)
                .to_vec(),
                large: vec![],
            },
            "candump" => Seeds {
                small: vec![candump_seed(80, 0), candump_seed(24, 1)],
                large: vec![candump_seed(4000, 2)],
            },
            other => return Err(std::io::Error::other(format!("unknown target `{other}`"))),
        })
    }
}

/// Every `*.dbtrace` one directory down (`golden/NAME/PIPELINE.dbtrace`).
fn files_in_dirs(dir: &Path) -> std::io::Result<Vec<std::path::PathBuf>> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir)? {
        let p = e?.path();
        if p.is_dir() {
            for f in std::fs::read_dir(&p)? {
                let f = f?.path();
                if f.extension().is_some_and(|x| x == "dbtrace") {
                    out.push(f);
                }
            }
        }
    }
    out.sort();
    Ok(out)
}

/// `rec` up to (not including) `until_ns`.
fn truncated(rec: &Recording, until_ns: i64) -> Recording {
    let mut r = rec.clone();
    for c in &mut r.channels {
        let n = c.times_ns.iter().take_while(|&&t| t < until_ns).count();
        c.times_ns.truncate(n);
        c.values.truncate(n * c.fields.len());
    }
    r
}

/// The first 200 ms and the first 20 ms of a few shipped recordings,
/// written by the library's own writer, in JSON and in CDR (the mcap
/// target then mutates the CDR messages and their `ros2msg` schemas too).
fn short_recordings(root: &Path) -> std::io::Result<Vec<Vec<u8>>> {
    let mut out = Vec::new();
    for name in SHORT_RECORDINGS {
        let path = root.join("recordings").join(format!("{name}.mcap"));
        let rec = from_mcap_bytes(&std::fs::read(&path)?, &path).map_err(std::io::Error::other)?;
        for ms in [200, 20] {
            let short = truncated(&rec, ms * 1_000_000);
            out.push(to_mcap_bytes(&short, &path).map_err(std::io::Error::other)?);
            out.push(
                to_mcap_bytes_as(&short, &path, Encoding::Cdr).map_err(std::io::Error::other)?,
            );
        }
    }
    Ok(out)
}

/// The first 50 frames of each golden trace of one recording.
fn short_traces(root: &Path) -> std::io::Result<Vec<Vec<u8>>> {
    let mut out = Vec::new();
    let dir = root.join("golden").join(SHORT_GOLDEN);
    let mut paths: Vec<_> = std::fs::read_dir(&dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    paths.sort();
    for p in paths
        .iter()
        .filter(|p| p.extension().is_some_and(|x| x == "dbtrace"))
    {
        let t = trace_file::read(p).map_err(std::io::Error::other)?;
        let width = t.header.fields.len();
        let frames = 50.min(t.header.frames as usize);
        let values = t.values[..frames * width].to_vec();
        let mut header = t.header.clone();
        header.frames = frames as u64;
        // this drivebench's schema, whatever the golden's (its hash kind)
        header.schema = trace_file::TRACE_SCHEMA;
        header.trace_hash = trace_hash(&values);
        out.push(trace_file::encode(&header, &values));
    }
    Ok(out)
}
