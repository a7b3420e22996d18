//! Adding a recording to the corpus (`drivebench add`): validated through
//! the recording reader, replayed through each of its pipelines before
//! anything is written ([`Addition::replay`]: streamed, the recording
//! decoded once for the pipelines whose calibrations convert its truth
//! alike, each trace spilled as it is made; else whole), then stored in
//! `recordings/` with a sidecar of its origin, entered in the manifest
//! ([`register`]) and, once accepted, its golden traces written.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use crate::corpus::{Case, Corpus, Entry, MANIFEST};
use crate::cpu::{Budget, CostTable};
use crate::firmware::pipeline::PipelineKind;
use crate::golden::trace_file;
use crate::session;
use crate::summary::Summary;
use crate::util::atomic_file::{write_atomic, write_atomic_with};
use crate::util::error_text::error_chain;

/// Where a corpus recording came from (`recordings/NAME.origin.toml`).
#[derive(Debug, Serialize)]
pub struct Origin {
    /// The file added: relative to the repository root when inside it,
    /// else only its file name (an absolute path of one machine does not
    /// belong in a committed file).
    source: String,
    bytes: u64,
    xxh3_64: String,
    kind: String,
    added_by: String,
}

/// A corpus name: letters, digits, `_` and `-` (no path separators).
pub fn valid_name(name: &str) -> bool {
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
    pub fn of(
        metadata: &BTreeMap<String, BTreeMap<String, String>>,
        file: &Path,
        imported: bool,
        root: &Path,
        bytes: u64,
        xxh3_64: String,
    ) -> Origin {
        let kind = metadata
            .get(crate::recording::META_RUN)
            .and_then(|m| m.get("kind"))
            .cloned()
            .unwrap_or_else(|| "field".into());
        Origin {
            source: source_name(file, root),
            bytes,
            xxh3_64,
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
/// entry; `wrote` is told each file.
pub fn register(
    corpus: &mut Corpus,
    target: &Path,
    name: &str,
    pipelines: &[PipelineKind],
    origin: &Origin,
    mut wrote: impl FnMut(&Path),
) -> Result<(), String> {
    let sidecar = target.with_extension("origin.toml");
    let text = toml::to_string(origin).map_err(|e| e.to_string())?;
    write_atomic(&sidecar, text.as_bytes()).map_err(|e| format!("{}: {e}", sidecar.display()))?;
    wrote(&sidecar);
    corpus.manifest.entries.push(Entry {
        recording: name.to_string(),
        scenario: None,
        pipelines: pipelines.iter().map(|p| p.name().to_string()).collect(),
        allow_wraps: None,
    });
    let manifest = corpus.root.join(MANIFEST);
    corpus
        .save()
        .map_err(|e| format!("{}: {e}", manifest.display()))?;
    wrote(&manifest);
    Ok(())
}

/// One pipeline's golden trace, made while it was replayed: encoded whole
/// (the whole-drive path) or spilled with its header (the streamed one).
enum Golden {
    Encoded(Vec<u8>),
    Spilled(Box<(trace_file::TraceHeader, trace_file::TraceWriter)>),
}

/// A recording replayed through the pipelines it is added with, nothing
/// written yet: each pipeline's summary, wrap count and (when accepted)
/// golden trace; the recording's size, content hash, metadata, and its
/// bytes when they were read whole.
pub struct Addition {
    pub summaries: Vec<Summary>,
    wraps: Vec<u64>,
    goldens: Vec<Option<Golden>>,
    pub bytes: u64,
    pub hash: String,
    pub metadata: crate::replay::drive_stream::Metadata,
    content: Option<Vec<u8>>,
}

/// Where [`Addition::store`] put the recording.
pub enum Stored {
    /// Copied to this file.
    Wrote(std::path::PathBuf),
    /// The file given is the corpus' copy already.
    Already(std::path::PathBuf),
}

impl Addition {
    /// Validates `recording` and replays it through `pipelines` under its
    /// corpus `name`, keeping each golden trace when `accept`. A recording
    /// whose content is in the corpus already is refused.
    pub fn replay(
        recording: &Path,
        corpus: &Corpus,
        pipelines: &[PipelineKind],
        name: &str,
        accept: bool,
    ) -> Result<Addition, String> {
        if let Some(s) = streamed(recording, accept, corpus, pipelines, name) {
            return Ok(s);
        }
        whole(recording, accept, corpus, pipelines, name)
    }

    /// Copies the recording into `recordings/` (unless it is there).
    pub fn store(&self, corpus: &Corpus, recording: &Path, name: &str) -> Result<Stored, String> {
        let target = corpus.stored_recording_path(name);
        if same_file(recording, &target) {
            return Ok(Stored::Already(target));
        }
        match &self.content {
            Some(bytes) => write_atomic(&target, bytes),
            None => write_atomic_with(&target, |f| {
                std::io::copy(&mut std::fs::File::open(recording)?, f).map(|_| ())
            }),
        }
        .map_err(|e| format!("{}: {e}", target.display()))?;
        Ok(Stored::Wrote(target))
    }

    /// Writes the golden traces (replayed with `accept`) of the entry
    /// `name`, once every trace is known not to wrap where the manifest
    /// does not allow it; `wrote` is told each file.
    pub fn write_goldens(
        self,
        corpus: &Corpus,
        name: &str,
        pipelines: &[PipelineKind],
        mut wrote: impl FnMut(&Path),
    ) -> Result<(), String> {
        for (wraps, p) in self.wraps.iter().zip(pipelines) {
            let id = format!("{name}/{p}");
            corpus.wraps_allowed(name, &id, *wraps)?;
        }
        for (golden, p) in self.goldens.into_iter().zip(pipelines) {
            let case = Case {
                recording: name.to_string(),
                pipeline: *p,
            };
            let file = corpus.trace_path(&case);
            match golden.expect("replayed with accept") {
                Golden::Encoded(bytes) => {
                    write_atomic(&file, &bytes).map_err(|e| format!("{}: {e}", file.display()))?
                }
                Golden::Spilled(spilled) => {
                    let (header, writer) = *spilled;
                    writer.finish(&file, &header).map_err(|e| error_chain(&e))?
                }
            }
            wrote(&file);
        }
        Ok(())
    }
}

/// The whole-drive path: the recording read and decoded whole, once for
/// every pipeline whose calibration converts its truth alike; each run
/// kept only as its summary, its wrap count and (when `accept`) its
/// encoded golden trace.
fn whole(
    recording: &Path,
    accept: bool,
    corpus: &Corpus,
    pipelines: &[PipelineKind],
    name: &str,
) -> Result<Addition, String> {
    let text = |e: &dyn std::error::Error| error_chain(e);
    let bytes = std::fs::read(recording).map_err(|e| format!("{}: {e}", recording.display()))?;
    // a file that is not a valid recording is that first, duplicate or not
    crate::recording::from_mcap_bytes(&bytes, recording).map_err(|e| text(&e))?;
    let hash = session::recording_hash(&bytes);
    if let Some(existing) = same_content(corpus, &hash) {
        return Err(format!(
            "{}: the same recording (content hash {hash}) is already in the corpus as `{existing}` ({}); nothing was added",
            recording.display(),
            corpus.stored_recording_path(&existing).display()
        ));
    }
    let mut drive: Option<(
        crate::replay::drive::Conversions,
        crate::replay::drive::Drive,
    )> = None;
    let (mut summaries, mut wraps, mut goldens) = (Vec::new(), Vec::new(), Vec::new());
    for &p in pipelines {
        let cal_file = corpus.calibration_path(p);
        let cal = crate::design::calibration::Calibration::load(&cal_file)
            .map_err(|e| text(&session::SessionError::from(e)))?;
        let conv = session::conversions(&cal);
        if drive.as_ref().is_none_or(|(c, _)| *c != conv) {
            drive = Some((
                conv,
                session::load_drive(recording, &cal).map_err(|e| text(&e))?,
            ));
        }
        let (_, d) = drive.as_ref().expect("just read");
        let mut r = session::ReplayOf {
            drive: d,
            recording,
            pipeline: p,
            cal: &cal,
            calibration: &cal_file,
            costs: &CostTable::shipped(),
            budget: Budget::THESIS,
        }
        .full()
        .map_err(|e| text(&e))?;
        // in the corpus it goes by its new name
        r.header.recording = name.to_string();
        r.summary.recording = name.to_string();
        goldens.push(
            accept.then(|| Golden::Encoded(trace_file::encode(&r.header, &r.fixed.trace.values))),
        );
        wraps.push(r.fixed.cpu.events().wraps());
        summaries.push(r.summary);
    }
    let (_, drive) = drive.expect("at least one pipeline");
    Ok(Addition {
        summaries,
        wraps,
        goldens,
        bytes: bytes.len() as u64,
        hash,
        metadata: drive.recording.metadata,
        content: Some(bytes),
    })
}

/// One pipeline's streamed replay: its summary, its wrap count, its trace
/// header and (with `--accept`) its trace, spilled.
struct Run {
    summary: Summary,
    wraps: u64,
    header: trace_file::TraceHeader,
    writer: Option<trace_file::TraceWriter>,
}

/// The recording validated and replayed streamed, decoded once for every
/// pipeline whose calibration converts its truth alike, each trace spilled
/// as it is made: nothing of the drive held. `None` when anything is amiss
/// (a duplicate, a calibration or a recording that does not load or
/// replay): the whole-drive path then reports it exactly as before.
fn streamed(
    file: &Path,
    accept: bool,
    corpus: &Corpus,
    pipelines: &[PipelineKind],
    name: &str,
) -> Option<Addition> {
    use std::sync::mpsc::sync_channel;
    use std::sync::Arc;
    let Ok(hash) = session::recording_hash_of_file(file) else {
        return None;
    };
    if same_content(corpus, &hash).is_some() {
        return None;
    }
    let mut cals = Vec::new();
    for &p in pipelines {
        let cal_file = corpus.calibration_path(p);
        let Ok(cal) = crate::design::calibration::Calibration::load(&cal_file) else {
            return None;
        };
        cals.push((cal_file, cal));
    }
    let Ok(mapped) = crate::recording::mapped::Mapped::open(file) else {
        return None;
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
            return None;
        }
    }
    let Ok(meta) = std::fs::metadata(file) else {
        return None;
    };
    let (mut summaries, mut wraps, mut goldens) = (Vec::new(), Vec::new(), Vec::new());
    for r in runs {
        let r = r.expect("every group ran");
        summaries.push(r.summary);
        wraps.push(r.wraps);
        goldens.push(r.writer.map(|w| Golden::Spilled(Box::new((r.header, w)))));
    }
    Some(Addition {
        summaries,
        wraps,
        goldens,
        bytes: meta.len(),
        hash,
        metadata: metadata.expect("at least one group"),
        content: None,
    })
}

fn same_file(a: &Path, b: &Path) -> bool {
    matches!((a.canonicalize(), b.canonicalize()), (Ok(x), Ok(y)) if x == y)
}
