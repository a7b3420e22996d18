//! `drivebench add RECORDING.mcap`: makes a recording a golden test. Validates
//! it through the recording reader, copies it into `recordings/` with a
//! sidecar describing its origin, adds it to the manifest, replays it and
//! shows the summaries; writes its golden traces only with `--accept`.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::corpus::{Corpus, Entry};
use crate::cpu::{Budget, CostTable};
use crate::firmware::pipeline::PipelineKind;
use crate::golden::trace_file;
use crate::session;

use super::{BadInput, CmdResult, Ctx, Outcome};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording to add (MCAP in the drivebench recording format), or a
    /// vehicle log with --mapping (imported as `drivebench import` does).
    recording: PathBuf,
    /// The log's mapping file: import the log first (docs/import.md).
    #[arg(long, value_name = "FILE")]
    mapping: Option<PathBuf>,
    /// The DBC file of a candump log (with --mapping).
    #[arg(long, value_name = "FILE", requires = "mapping")]
    dbc: Option<PathBuf>,
    /// Its name in the corpus (default: the file name without .mcap).
    #[arg(long)]
    name: Option<String>,
    /// Pipelines that gate it, comma-separated.
    #[arg(long, default_value = "kf5,kf5-rls,kf4,kf6", value_delimiter = ',')]
    pipelines: Vec<String>,
    /// Write its golden traces after showing the summaries.
    #[arg(long)]
    accept: bool,
}

/// Where a corpus recording came from (`recordings/NAME.origin.toml`).
#[derive(Debug, Serialize)]
struct Origin {
    /// The file added: relative to the repository root when inside it,
    /// else only its file name (an absolute path of one machine does not
    /// belong in a committed file).
    source: String,
    bytes: u64,
    fnv1a64: String,
    kind: String,
    added_by: String,
}

/// A corpus name: letters, digits, `_` and `-` (no path separators).
pub(super) fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

/// `file` as the origin sidecar records it ([`Origin::source`]).
fn source_name(file: &Path, root: &Path) -> String {
    let abs = |p: &Path| p.canonicalize().unwrap_or_else(|_| p.to_path_buf());
    match abs(file).strip_prefix(abs(root)) {
        Ok(rel) => rel.to_string_lossy().replace('\\', "/"),
        Err(_) => file
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
    }
}

/// The corpus entry whose recording has this content hash, if any.
fn same_content(corpus: &Corpus, hash: &str) -> Option<String> {
    corpus
        .manifest
        .entries
        .iter()
        .find(|e| {
            // (a recording synthesised at check time is not read: adding
            // a copy of one is not worth a synthesis per add)
            std::fs::read(corpus.stored_recording_path(&e.recording))
                .is_ok_and(|b| session::recording_hash(&b) == hash)
        })
        .map(|e| e.recording.clone())
}

pub fn run(args: Args, ctx: &Ctx) -> CmdResult {
    let Some(mapping) = args.mapping.clone() else {
        return add(args, None, ctx);
    };
    // a log: imported in memory, checked by the reader, then added from a
    // private temporary file that is removed whatever happens
    let name = args
        .name
        .clone()
        .unwrap_or_else(|| session::recording_name(&args.recording));
    let label = PathBuf::from(format!("{name}.mcap"));
    let (bytes, report) =
        super::import::import_bytes(&args.recording, &mapping, args.dbc.as_deref(), &label)?;
    ctx.note(format_args!(
        "imported {}:\n{report}",
        args.recording.display()
    ));
    let tmp = std::env::temp_dir().join(format!("drivebench-add-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&tmp).map_err(|e| BadInput(format!("{}: {e}", tmp.display())))?;
    let file = tmp.join(&label);
    let result = crate::atomic_file::write_atomic(&file, &bytes)
        .map_err(|e| BadInput(format!("{}: {e}", file.display())))
        .and_then(|()| {
            let source = args.recording.clone();
            add(
                Args {
                    recording: file.clone(),
                    name: Some(name),
                    ..args
                },
                Some(source),
                ctx,
            )
        });
    let _ = std::fs::remove_dir_all(&tmp);
    result
}

/// Adds an MCAP recording; `source` is the log it was imported from.
fn add(args: Args, source: Option<PathBuf>, ctx: &Ctx) -> CmdResult {
    let pipelines: Vec<PipelineKind> = args
        .pipelines
        .iter()
        .map(|p| PipelineKind::parse(p.trim()))
        .collect::<Result<_, _>>()
        .map_err(BadInput)?;
    let name = args
        .name
        .clone()
        .unwrap_or_else(|| session::recording_name(&args.recording));
    if !valid_name(&name) {
        return Err(BadInput(format!(
            "`{name}` is not a corpus name: use letters, digits, _ and -"
        )));
    }
    let mut corpus = Corpus::open(&ctx.root()?)?;
    if corpus.manifest.entries.iter().any(|e| e.recording == name) {
        return Err(BadInput(format!(
            "`{name}` is already in the corpus; choose another --name"
        )));
    }
    // validate through the real reader and replay before anything is written;
    // the recording is decoded once for every pipeline whose calibration
    // converts its truth alike, and each run is kept only as its summary,
    // its wrap count and (with --accept) its encoded golden trace
    let bytes = std::fs::read(&args.recording)
        .map_err(|e| BadInput(format!("{}: {e}", args.recording.display())))?;
    // a file that is not a valid recording is that first, duplicate or not
    crate::recording::from_mcap_bytes(&bytes, &args.recording)?;
    let hash = session::recording_hash(&bytes);
    if let Some(existing) = same_content(&corpus, &hash) {
        return Err(BadInput(format!(
            "{}: the same recording (content hash {hash}) is already in the corpus as `{existing}` ({}); nothing was added",
            args.recording.display(),
            corpus.stored_recording_path(&existing).display()
        )));
    }
    let mut drive: Option<(crate::drive::Conversions, crate::drive::Drive)> = None;
    let mut runs = Vec::new();
    for &p in &pipelines {
        let cal_file = corpus.calibration_path(p);
        let cal = crate::design::calibration::Calibration::load(&cal_file)
            .map_err(session::SessionError::from)?;
        let conv = session::conversions(&cal);
        if drive.as_ref().is_none_or(|(c, _)| *c != conv) {
            drive = Some((conv, session::load_drive(&args.recording, &cal)?));
        }
        let (_, d) = drive.as_ref().expect("just read");
        let mut r = session::ReplayOf {
            drive: d,
            recording: &args.recording,
            pipeline: p,
            cal: &cal,
            calibration: &cal_file,
            costs: &CostTable::shipped(),
            budget: Budget::THESIS,
        }
        .full()?;
        // in the corpus it goes by its new name
        r.header.recording = name.clone();
        r.summary.recording = name.clone();
        let encoded = args
            .accept
            .then(|| trace_file::encode(&r.header, &r.fixed.trace.values));
        runs.push((r.summary, r.fixed.cpu.events().wraps(), encoded));
    }
    let (_, drive) = drive.expect("at least one pipeline");
    let target = corpus.stored_recording_path(&name);
    if same_file(&args.recording, &target) {
        ctx.note(format_args!(
            "{} is already in recordings/",
            target.display()
        ));
    } else {
        ctx.write(&target, &bytes)?;
    }
    let kind = drive
        .recording
        .metadata
        .get(crate::recording::META_RUN)
        .and_then(|m| m.get("kind"))
        .cloned()
        .unwrap_or_else(|| "field".into());
    let kind = if source.is_some() {
        format!("{kind} (imported)")
    } else {
        kind
    };
    let origin = Origin {
        source: source_name(source.as_ref().unwrap_or(&args.recording), &corpus.root),
        bytes: bytes.len() as u64,
        fnv1a64: hash,
        kind,
        added_by: format!("drivebench {}", env!("CARGO_PKG_VERSION")),
    };
    let sidecar = target.with_extension("origin.toml");
    let text = toml::to_string(&origin).map_err(|e| BadInput(e.to_string()))?;
    ctx.write(&sidecar, text.as_bytes())?;
    corpus.manifest.entries.push(Entry {
        recording: name.clone(),
        scenario: None,
        pipelines: pipelines.iter().map(|p| p.name().to_string()).collect(),
        allow_wraps: None,
    });
    let manifest = corpus.root.join(crate::corpus::MANIFEST);
    corpus
        .save()
        .map_err(|e| BadInput(format!("{}: {e}", manifest.display())))?;
    ctx.wrote(&manifest);
    ctx.note(format_args!(
        "added {name} to the corpus (undo: drivebench remove {name})\n"
    ));
    for (summary, _, _) in &runs {
        println!("{summary}");
    }
    if args.accept {
        for ((_, wraps, _), p) in runs.iter().zip(&pipelines) {
            let id = format!("{name}/{p}");
            corpus.wraps_allowed(&name, &id, *wraps).map_err(BadInput)?;
        }
        for ((_, _, encoded), p) in runs.iter().zip(&pipelines) {
            let case = crate::corpus::Case {
                recording: name.clone(),
                pipeline: *p,
            };
            let file = corpus.trace_path(&case);
            let encoded = encoded.as_ref().expect("encoded with --accept");
            ctx.write(&file, encoded)?;
        }
        ctx.note(format_args!("record its summary snapshot with `INSTA_UPDATE=always cargo test --test corpus {name}` (or `cargo insta test --review`); the corpus test runs every manifest entry"));
    } else {
        ctx.note(format_args!("review the summaries above, then write the golden traces with `drivebench bless {name} --accept`"));
    }
    Ok(Outcome::Success)
}

fn same_file(a: &Path, b: &Path) -> bool {
    matches!((a.canonicalize(), b.canonicalize()), (Ok(x), Ok(y)) if x == y)
}
