//! `drivebench add RECORDING.mcap`: makes a recording a golden test. Validates
//! it through the recording reader, copies it into `recordings/` with a
//! sidecar describing its origin, adds it to the manifest, replays it and
//! shows the summaries; writes its golden traces only with `--accept`.

use std::collections::BTreeMap;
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
            session::recording_hash_of_file(&corpus.stored_recording_path(&e.recording))
                .is_ok_and(|h| h == hash)
        })
        .map(|e| e.recording.clone())
}

impl Origin {
    /// Where an added recording came from: `file` (an imported log when
    /// `imported`), its size and hash, and the kind its run metadata gives
    /// (`field` without one).
    fn of(
        metadata: &BTreeMap<String, BTreeMap<String, String>>,
        file: &Path,
        imported: bool,
        root: &Path,
        bytes: u64,
        fnv1a64: String,
    ) -> Origin {
        let kind = metadata
            .get(crate::recording::META_RUN)
            .and_then(|m| m.get("kind"))
            .cloned()
            .unwrap_or_else(|| "field".into());
        Origin {
            source: source_name(file, root),
            bytes,
            fnv1a64,
            kind: if imported {
                format!("{kind} (imported)")
            } else {
                kind
            },
            added_by: format!("drivebench {}", env!("CARGO_PKG_VERSION")),
        }
    }
}

/// Writes the recording's origin sidecar beside `target` and its manifest
/// entry, and says how to undo it.
fn register(
    ctx: &Ctx,
    corpus: &mut Corpus,
    target: &Path,
    name: &str,
    pipelines: &[PipelineKind],
    origin: &Origin,
) -> Result<(), BadInput> {
    let sidecar = target.with_extension("origin.toml");
    let text = toml::to_string(origin).map_err(|e| BadInput(e.to_string()))?;
    ctx.write(&sidecar, text.as_bytes())?;
    corpus.manifest.entries.push(Entry {
        recording: name.to_string(),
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
    Ok(())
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
    let result = crate::util::atomic_file::write_atomic(&file, &bytes)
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
    if let Some(streamed) = streamed(&args, &corpus, &pipelines, &name)? {
        return finish(args, source, ctx, corpus, &pipelines, &name, streamed);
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
    let mut drive: Option<(
        crate::replay::drive::Conversions,
        crate::replay::drive::Drive,
    )> = None;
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
    let origin = Origin::of(
        &drive.recording.metadata,
        source.as_ref().unwrap_or(&args.recording),
        source.is_some(),
        &corpus.root,
        bytes.len() as u64,
        hash,
    );
    register(ctx, &mut corpus, &target, &name, &pipelines, &origin)?;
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

/// One pipeline's streamed replay: its summary, its wrap count, its trace
/// header and (with `--accept`) its trace, spilled.
struct Run {
    summary: crate::summary::Summary,
    wraps: u64,
    header: trace_file::TraceHeader,
    writer: Option<trace_file::TraceWriter>,
}

/// What the streamed path found: each pipeline's run, the recording's
/// size, content hash and metadata.
struct Streamed {
    runs: Vec<Run>,
    bytes: u64,
    hash: String,
    metadata: crate::replay::drive_stream::Metadata,
}

/// The recording validated and replayed streamed, decoded once for every
/// pipeline whose calibration converts its truth alike, each trace spilled
/// as it is made: nothing of the drive held. `None` when anything is amiss
/// (a duplicate, a calibration or a recording that does not load or
/// replay): the whole-drive path then reports it exactly as before.
fn streamed(
    args: &Args,
    corpus: &Corpus,
    pipelines: &[PipelineKind],
    name: &str,
) -> Result<Option<Streamed>, BadInput> {
    use std::sync::mpsc::sync_channel;
    use std::sync::Arc;
    let file = &args.recording;
    let Ok(hash) = session::recording_hash_of_file(file) else {
        return Ok(None);
    };
    if same_content(corpus, &hash).is_some() {
        return Ok(None);
    }
    let mut cals = Vec::new();
    for &p in pipelines {
        let cal_file = corpus.calibration_path(p);
        let Ok(cal) = crate::design::calibration::Calibration::load(&cal_file) else {
            return Ok(None);
        };
        cals.push((cal_file, cal));
    }
    let Ok(mapped) = crate::recording::mapped::Mapped::open(file) else {
        return Ok(None);
    };
    let shape = crate::replay::drive_stream::Shape::of(mapped.bytes());
    let costs = CostTable::shipped();
    let dir = corpus.root.clone();
    let mut runs: Vec<Option<Run>> = (0..pipelines.len()).map(|_| None).collect();
    let mut metadata = None;
    // the pipelines in groups of alike conversions, each group one decoding
    let mut left: Vec<usize> = (0..pipelines.len()).collect();
    while let Some(&first) = left.first() {
        let conv = session::conversions(&cals[first].1);
        let (group, rest): (Vec<usize>, Vec<usize>) = left
            .iter()
            .partition(|&&i| session::conversions(&cals[i].1) == conv);
        left = rest;
        let done = std::thread::scope(|s| {
            let mut senders = Vec::new();
            let handles: Vec<_> = group
                .iter()
                .map(|&i| {
                    let (tx, rx) = sync_channel::<Arc<crate::replay::drive_stream::FrameBlock>>(
                        crate::session::stream::DEPTH,
                    );
                    senders.push(tx);
                    let (cal_file, cal) = &cals[i];
                    let (costs, dir, hash) = (&costs, &dir, &hash);
                    let accept = args.accept;
                    s.spawn(move || {
                        let of = crate::session::stream::StreamOf {
                            pipeline: pipelines[i],
                            cal,
                            costs,
                            budget: Budget::THESIS,
                            truth: shape.truth,
                            measured: Some(crate::replay::drive::Measured {
                                motor_rpm: Vec::new(),
                                vehicle_rpm: shape.wheel.then(Vec::new),
                            }),
                            frames_hint: 0,
                            history: false,
                        };
                        let mut writer: Option<std::io::Result<trace_file::TraceWriter>> = None;
                        let r = of.run(
                            name,
                            |out| {
                                for b in rx {
                                    if !out((*b).clone()) {
                                        break;
                                    }
                                }
                                Ok::<(), std::convert::Infallible>(())
                            },
                            |fields, block| {
                                if !accept {
                                    return;
                                }
                                let w = writer.get_or_insert_with(|| {
                                    trace_file::TraceWriter::new(fields.len(), dir)
                                });
                                if let Ok(t) = w {
                                    if let Err(e) = t.rows(block) {
                                        *w = Err(e);
                                    }
                                }
                            },
                        );
                        let s = r.unwrap_or_else(|e| match e {}).ok()?;
                        let writer = match writer {
                            Some(w) => Some(w.ok()?),
                            None if accept => {
                                Some(trace_file::TraceWriter::new(s.fields.len(), dir).ok()?)
                            }
                            None => None,
                        };
                        let mut header = session::HeaderOf {
                            recording: file,
                            recording_hash: hash,
                            pipeline: pipelines[i],
                            cal,
                            calibration: cal_file,
                            costs,
                        }
                        .header(
                            &s.fields,
                            s.summary.frames,
                            s.cpu.events().total(),
                            s.summary.trace_hash.clone(),
                        );
                        header.recording = name.to_string();
                        Some(Run {
                            summary: s.summary,
                            wraps: s.cpu.events().wraps(),
                            header,
                            writer,
                        })
                    })
                })
                .collect();
            let release = |a, b| mapped.release(a, b);
            let decoded = crate::replay::drive_stream::stream_frames_metadata(
                mapped.bytes(),
                &release,
                file,
                conv,
                &mut |block| {
                    let block = Arc::new(block);
                    let mut any = false;
                    for tx in &senders {
                        any |= tx.send(block.clone()).is_ok();
                    }
                    any
                },
            );
            drop(senders);
            let mut all = true;
            for (&i, h) in group.iter().zip(handles) {
                runs[i] = h.join().expect("a streamed replay does not panic");
                all &= runs[i].is_some();
            }
            match decoded {
                Ok(m) if all => {
                    metadata = Some(m);
                    true
                }
                _ => false,
            }
        });
        if !done {
            return Ok(None);
        }
    }
    let Ok(meta) = std::fs::metadata(file) else {
        return Ok(None);
    };
    Ok(Some(Streamed {
        runs: runs
            .into_iter()
            .map(|r| r.expect("every group ran"))
            .collect(),
        bytes: meta.len(),
        hash,
        metadata: metadata.expect("at least one group"),
    }))
}

/// The rest of `add` once the streamed path has replayed it: the
/// recording copied into the corpus, its sidecar and manifest entry, the
/// summaries shown, the golden traces written with `--accept`; as the
/// whole-drive path does it.
fn finish(
    args: Args,
    source: Option<PathBuf>,
    ctx: &Ctx,
    mut corpus: Corpus,
    pipelines: &[PipelineKind],
    name: &str,
    s: Streamed,
) -> CmdResult {
    let target = corpus.stored_recording_path(name);
    if same_file(&args.recording, &target) {
        ctx.note(format_args!(
            "{} is already in recordings/",
            target.display()
        ));
    } else {
        crate::util::atomic_file::write_atomic_with(&target, |f| {
            std::io::copy(&mut std::fs::File::open(&args.recording)?, f).map(|_| ())
        })
        .map_err(|e| BadInput(format!("{}: {e}", target.display())))?;
        ctx.wrote(&target);
    }
    let origin = Origin::of(
        &s.metadata,
        source.as_ref().unwrap_or(&args.recording),
        source.is_some(),
        &corpus.root,
        s.bytes,
        s.hash.clone(),
    );
    register(ctx, &mut corpus, &target, name, pipelines, &origin)?;
    for r in &s.runs {
        println!("{}", r.summary);
    }
    if args.accept {
        for (r, p) in s.runs.iter().zip(pipelines) {
            let id = format!("{name}/{p}");
            corpus.wraps_allowed(name, &id, r.wraps).map_err(BadInput)?;
        }
        for (r, p) in s.runs.into_iter().zip(pipelines) {
            let case = crate::corpus::Case {
                recording: name.to_string(),
                pipeline: *p,
            };
            let file = corpus.trace_path(&case);
            let writer = r.writer.expect("spilled with --accept");
            writer.finish(&file, &r.header)?;
            ctx.wrote(&file);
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
