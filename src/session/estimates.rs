//! A replay's estimates written beside the channels of its recording
//! (`replay -o FILE.mcap`, for Foxglove; `docs/replay-output.md`), in two
//! streamed passes: the replay spills its estimates as its frames come
//! ([`EstimateSpill`]), then the recording is read again a chunk at a time
//! and encoded with them, in time order, into the output
//! ([`EstimateSpill::write`]). Nothing grows with the drive: the rows held
//! are those between the channels' latest times.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::Path;

use crate::firmware::frame::{Field, Format};
use crate::firmware::{kf, rls};
use crate::golden::trace_file::TraceHeader;
use crate::recording::mapped::Mapped;
use crate::recording::{schema, Channel, RecordingError, Rows, StreamEncoder};
use crate::util::atomic_file::Pending;
use crate::util::spill::Spilled;

/// Rows read from the recording between two blocks handed to the encoder.
const BLOCK_ROWS: usize = 1 << 14;

/// A field's raw integers to its units.
fn scale(f: &Field) -> f64 {
    match f.format {
        Format::Q(q) => 1.0 / (1u64 << q) as f64,
        Format::Count | Format::Flag => 1.0,
    }
}

/// Fields of the trace: each one's column and its raw-to-units scale.
type Columns = Vec<(usize, f64)>;

/// The estimates of a replay, spilled as its rows come: `/estimate/speed`
/// every frame (`omega_m` and `v_v` over the calibration's rpm per m/s),
/// and for a pipeline with a mass estimator `/estimate/mass` every 10
/// frames (the selected mass, its flag and the RLS mass), each value as
/// f64 bits.
#[derive(Debug)]
pub struct EstimateSpill {
    per_mps: f64,
    /// The columns and scales of `omega_m`, `v_v`; and of the three mass
    /// fields; found at the first rows.
    columns: Option<[Option<Columns>; 2]>,
    speed: Spilled,
    mass: Spilled,
    frames: usize,
}

impl EstimateSpill {
    /// For a replay whose calibration gives `motor_rpm_per_vehicle_mps`.
    pub fn new(motor_rpm_per_vehicle_mps: f64) -> EstimateSpill {
        EstimateSpill {
            per_mps: motor_rpm_per_vehicle_mps,
            columns: None,
            speed: Spilled::new(),
            mass: Spilled::new(),
            frames: 0,
        }
    }

    /// The next rows of the trace, row-major.
    pub fn rows(&mut self, fields: &[Field], rows: &[i32]) {
        let columns = self.columns.get_or_insert_with(|| {
            let find = |names: &[&str]| -> Option<Columns> {
                names
                    .iter()
                    .map(|n| {
                        let j = fields.iter().position(|f| f.name == *n)?;
                        Some((j, scale(&fields[j])))
                    })
                    .collect()
            };
            [
                find(&[kf::OMEGA_M, kf::V_V]),
                find(&[
                    rls::SELECTED_MASS.name,
                    rls::MASS_SELECTED.name,
                    rls::RLS_MASS.name,
                ]),
            ]
        });
        for row in rows.chunks_exact(fields.len().max(1)) {
            let k = self.frames;
            self.frames += 1;
            if let Some(c) = &columns[0] {
                let value = |i: usize| row[c[i].0] as f64 * c[i].1;
                self.speed.push(value(0).to_bits());
                self.speed.push((value(1) / self.per_mps).to_bits());
            }
            if let Some(c) = columns[1].as_ref().filter(|_| k.is_multiple_of(10)) {
                for &(j, s) in c {
                    self.mass.push((row[j] as f64 * s).to_bits());
                }
            }
        }
    }

    /// Writes `out`: the recording's channels (without any estimates an
    /// earlier replay wrote) plus these, at the time each frame's estimate
    /// is for (`replay::frame_time_ns` from the first torque sample), and a
    /// `drivebench.replay` metadata record of what made them (`header`,
    /// the replay's; `calibration`, its file). The bytes are those of the
    /// whole recording with the estimates encoded at once
    /// ([`StreamEncoder`]); the file is put in place complete.
    pub fn write(
        self,
        out: &Path,
        recording: &Path,
        header: &TraceHeader,
        calibration: &Path,
    ) -> Result<(), RecordingError> {
        let io = |e: std::io::Error| RecordingError {
            file: out.to_path_buf(),
            channel: None,
            time_ns: None,
            message: format!("cannot write: {e}"),
        };
        let mapped = Mapped::open(recording).map_err(|e| RecordingError {
            file: recording.to_path_buf(),
            channel: None,
            time_ns: None,
            message: format!("cannot read: {e}"),
        })?;
        let mut pending = Pending::create(out).map_err(io)?;
        let file =
            std::io::BufWriter::with_capacity(1 << 20, pending.file().try_clone().map_err(io)?);
        let release = |a, b| mapped.release(a, b);
        let merge: RefCell<Option<Merge>> = RefCell::new(None);
        let failed: RefCell<Option<RecordingError>> = RefCell::new(None);
        let file = RefCell::new(file);
        let (merge_ref, failed_ref, file_ref) = (&merge, &failed, &file);
        let spill = &self;
        let mut metadata =
            crate::recording::read_rows(mapped.bytes(), &release, recording, |declared| {
                match Merge::new(declared, spill, out) {
                    Ok(m) => *merge_ref.borrow_mut() = Some(m),
                    Err(e) => *failed_ref.borrow_mut() = Some(e),
                }
                move |k: usize, t: i64, row: &[f64]| {
                    let mut failed = failed_ref.borrow_mut();
                    if failed.is_some() {
                        return;
                    }
                    if let Some(m) = merge_ref.borrow_mut().as_mut() {
                        if let Err(e) = m.row(k, t, row, &mut *file_ref.borrow_mut()) {
                            *failed = Some(e);
                        }
                    }
                }
            })?;
        if let Some(e) = failed.into_inner() {
            return Err(e);
        }
        let mut file = file.into_inner();
        let mut m = merge
            .into_inner()
            .expect("a recording read declares its channels");
        m.flush(i64::MAX, &mut file)?;
        metadata.insert(
            "drivebench.replay".to_string(),
            BTreeMap::from([
                ("pipeline".to_string(), header.pipeline.clone()),
                ("calibration".to_string(), calibration.display().to_string()),
                (
                    "calibration_hash".to_string(),
                    header.calibration_hash.clone(),
                ),
                ("trace_hash".to_string(), header.trace_hash.clone()),
                ("recording_hash".to_string(), header.recording_hash.clone()),
                (
                    "tool".to_string(),
                    format!("drivebench {}", env!("CARGO_PKG_VERSION")),
                ),
            ]),
        );
        let rest = m.encoder.finish(&metadata);
        file.write_all(&rest).map_err(io)?;
        file.flush().map_err(io)?;
        drop(file);
        pending.commit().map_err(io)
    }
}

/// The recording's rows and the estimates merged into the encoder, a
/// block at a time: each block every row before a time `T` that every
/// channel has passed (a channel's times strictly increase, so no later
/// row comes before `T`), as [`StreamEncoder::rows`] wants them.
struct Merge<'s> {
    encoder: StreamEncoder,
    /// The recording's channel `k` is the output's `out_of[k]`, or
    /// dropped (an estimate an earlier replay wrote).
    out_of: Vec<Option<usize>>,
    /// Rows held per output channel (estimates last; their rows rounded as
    /// a channel stores them).
    held: Vec<Channel>,
    /// Each recording channel's latest time.
    latest: Vec<Option<i64>>,
    rows: usize,
    /// Rows held when the next block is cut.
    next_cut: usize,
    torque: Option<usize>,
    t0: Option<i64>,
    speed: Option<(usize, crate::util::spill::SpilledIter<'s>)>,
    mass: Option<(usize, crate::util::spill::SpilledIter<'s>)>,
    /// Frames of the estimates passed to the blocks, per estimate.
    speed_k: usize,
    mass_k: usize,
    frames: usize,
    path: std::path::PathBuf,
}

impl<'s> Merge<'s> {
    fn new(
        declared: &[Channel],
        spill: &'s EstimateSpill,
        out: &Path,
    ) -> Result<Merge<'s>, RecordingError> {
        let is_estimate =
            |c: &Channel| c.topic == schema::ESTIMATE_SPEED || c.topic == schema::ESTIMATE_MASS;
        let mut channels: Vec<Channel> = Vec::new();
        let mut out_of = Vec::new();
        for c in declared {
            if is_estimate(c) {
                out_of.push(None);
            } else {
                out_of.push(Some(channels.len()));
                channels.push(Channel {
                    topic: c.topic.clone(),
                    period_ns: c.period_ns,
                    fields: c.fields.clone(),
                    times_ns: Vec::new(),
                    values: Vec::new(),
                });
            }
        }
        let spec = |topic| schema::spec(topic).expect("a drivebench channel");
        let columns = spill.columns.as_ref();
        let mut estimate = |topic, has: bool, words: &'s Spilled| {
            has.then(|| {
                channels.push(Channel::from_spec(spec(topic)));
                (channels.len() - 1, words.iter())
            })
        };
        let speed = estimate(
            schema::ESTIMATE_SPEED,
            columns.is_some_and(|c| c[0].is_some()),
            &spill.speed,
        );
        let mass = estimate(
            schema::ESTIMATE_MASS,
            columns.is_some_and(|c| c[1].is_some()),
            &spill.mass,
        );
        let encoder = StreamEncoder::new(&channels, out)?;
        Ok(Merge {
            encoder,
            torque: declared
                .iter()
                .position(|c| c.topic == schema::TORQUE_DEMAND),
            latest: vec![None; declared.len()],
            out_of,
            held: channels,
            rows: 0,
            next_cut: BLOCK_ROWS,
            t0: None,
            speed,
            mass,
            speed_k: 0,
            mass_k: 0,
            frames: spill.frames,
            path: out.to_path_buf(),
        })
    }

    fn row(
        &mut self,
        k: usize,
        t: i64,
        row: &[f64],
        file: &mut impl std::io::Write,
    ) -> Result<(), RecordingError> {
        if Some(k) == self.torque && self.t0.is_none() {
            self.t0 = Some(t);
        }
        self.latest[k] = Some(t);
        let Some(o) = self.out_of[k] else {
            return Ok(());
        };
        let c = &mut self.held[o];
        c.times_ns.push(t);
        c.values.extend_from_slice(row);
        self.rows += 1;
        if self.rows >= self.next_cut {
            let before = self.latest.iter().copied().min().flatten();
            if let Some(t) = before {
                self.flush(t, file)?;
            }
        }
        Ok(())
    }

    /// Every row held before `before` and the estimates before it, to
    /// the encoder, and the bytes it finished to `file`.
    fn flush(&mut self, before: i64, file: &mut impl std::io::Write) -> Result<(), RecordingError> {
        let t0 = self.t0.unwrap_or(i64::MAX);
        let frame_time = |k: usize| crate::replay::frame_time_ns(t0, k);
        // the estimates up to `before`, as a channel stores them
        if let Some((o, words)) = &mut self.speed {
            while self.speed_k < self.frames && t0 != i64::MAX && frame_time(self.speed_k) < before
            {
                let (a, b) = (words.next(), words.next());
                let (Some(a), Some(b)) = (a, b) else { break };
                self.held[*o].push(
                    frame_time(self.speed_k),
                    &[f64::from_bits(a), f64::from_bits(b)],
                );
                self.speed_k += 1;
            }
        }
        if let Some((o, words)) = &mut self.mass {
            while self.mass_k < self.frames && t0 != i64::MAX && frame_time(self.mass_k) < before {
                let row: Vec<f64> = words.by_ref().take(3).map(f64::from_bits).collect();
                if row.len() < 3 {
                    break;
                }
                self.held[*o].push(frame_time(self.mass_k), &row);
                self.mass_k += 10;
            }
        }
        let cut: Vec<usize> = self
            .held
            .iter()
            .map(|c| c.times_ns.partition_point(|&t| t < before))
            .collect();
        let rows: Vec<Rows> = self
            .held
            .iter()
            .zip(&cut)
            .map(|(c, &n)| Rows {
                times_ns: &c.times_ns[..n],
                values: &c.values[..n * c.fields.len()],
            })
            .collect();
        self.encoder.rows(&rows)?;
        for (c, &n) in self.held.iter_mut().zip(&cut) {
            c.times_ns.drain(..n);
            c.values.drain(..n * c.fields.len());
        }
        self.rows = self.held.iter().map(|c| c.times_ns.len()).sum();
        self.next_cut = self.rows + BLOCK_ROWS;
        file.write_all(&self.encoder.take_written())
            .map_err(|e| RecordingError {
                file: self.path.clone(),
                channel: None,
                time_ns: None,
                message: format!("cannot write: {e}"),
            })
    }
}
