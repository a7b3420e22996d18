//! Bad input through the real binary (issue 11, `docs/bad-input.md`): every
//! class exits 2 (or 1, where it is drift), with a message naming the file
//! and the entry or field, and leaves nothing written.
//!
//! Organised by group: gate semantics, golden headers, a changed recording,
//! stale headers, calibrations. Each test builds its own corpus in a temporary
//! root from the shipped files with the helpers at the top.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Output;

use drivebench::design::calibration::Calibration;
use drivebench::golden::trace_file::{self, HashKind, StoredTrace};

use crate::cli;
use cli::{text, TempDir};

// ---------------------------------------------------------------- helpers

/// The shipped recording the corpora here are built from.
const RECORDING: &str = "locked_25pct";

/// A corpus in a fresh temporary directory, removed on drop.
struct Root {
    dir: TempDir,
    root: PathBuf,
}

impl Root {
    /// A corpus of the shipped [`RECORDING`] through `pipelines`, with its
    /// shipped goldens and calibrations.
    fn new(tag: &str, pipelines: &[&str]) -> Root {
        let dir = TempDir::new(&format!("bad-{tag}"));
        let root = dir.path().to_path_buf();
        let repo = cli::repo();
        fs::create_dir_all(root.join("recordings")).unwrap();
        fs::create_dir_all(root.join(format!("golden/{RECORDING}"))).unwrap();
        cli::copy_dir(&repo.join("calibrations"), &root.join("calibrations"));
        let rec = format!("recordings/{RECORDING}.mcap");
        fs::copy(repo.join(&rec), root.join(&rec)).unwrap();
        for p in pipelines {
            let g = format!("golden/{RECORDING}/{p}.dbtrace");
            fs::copy(repo.join(&g), root.join(&g)).unwrap();
        }
        let list: Vec<String> = pipelines.iter().map(|p| format!("\"{p}\"")).collect();
        let r = Root { dir, root };
        r.write(
            "golden/manifest.toml",
            &format!(
                "[[entry]]\nrecording = \"{RECORDING}\"\npipelines = [{}]\n",
                list.join(", ")
            ),
        );
        r
    }

    fn path(&self, rel: &str) -> PathBuf {
        self.root.join(rel)
    }

    fn write(&self, rel: &str, text: &str) {
        fs::write(self.path(rel), text).unwrap();
    }

    /// Runs `drivebench ARGS --root ROOT`.
    fn run(&self, args: &[&str]) -> Output {
        cli::run_at(self.dir.path(), args)
    }

    /// Every file under the root and its bytes.
    fn files(&self) -> BTreeMap<PathBuf, Vec<u8>> {
        fn walk(dir: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
            for e in fs::read_dir(dir).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    walk(&p, out);
                } else {
                    out.insert(p.clone(), fs::read(&p).unwrap());
                }
            }
        }
        let mut out = BTreeMap::new();
        walk(&self.root, &mut out);
        out
    }

    /// Runs `args`, and asserts exit `code`, that the output names every
    /// one of `names`, and that no file under the root changed. Returns the
    /// output text.
    fn refuses(&self, args: &[&str], code: i32, names: &[&str]) -> String {
        let root = self.root.to_str().unwrap().to_string();
        let mut with_root = args.to_vec();
        with_root.extend(["--root", &root]);
        self.refuses_exactly(&with_root, code, names)
    }

    /// [`Root::refuses`] for a subcommand that takes no `--root` (`replay`).
    fn refuses_exactly(&self, args: &[&str], code: i32, names: &[&str]) -> String {
        let before = self.files();
        let o = cli::run(args);
        let t = text(&o);
        assert_eq!(o.status.code(), Some(code), "{args:?}: {t}");
        for n in names {
            assert!(t.contains(n), "{args:?}: `{n}` not in: {t}");
        }
        assert!(t.contains("drivebench: error:"), "{args:?}: {t}");
        assert!(self.files() == before, "{args:?} wrote something: {t}");
        t
    }

    /// Rewrites a golden of [`RECORDING`] through `edit`, its trace hash
    /// of its (maybe edited) schema's kind.
    fn edit_golden(&self, pipeline: &str, edit: impl FnOnce(&mut StoredTrace)) -> PathBuf {
        let file = self.path(&format!("golden/{RECORDING}/{pipeline}.dbtrace"));
        let mut g = trace_file::read(&file).unwrap();
        edit(&mut g);
        g.header.trace_hash = HashKind::of_schema(g.header.schema).trace_hash(&g.values);
        trace_file::write(&file, &g.header, &g.values).unwrap();
        file
    }

    /// Replaces `from` by `to` (once, and it must be there) in a file.
    fn replace(&self, rel: &str, from: &str, to: &str) {
        let text = fs::read_to_string(self.path(rel)).unwrap();
        assert!(text.contains(from), "{rel} has no `{from}`");
        self.write(rel, &text.replacen(from, to, 1));
    }
}

/// The line of the check table for case `NAME/PIPELINE`.
fn case_line<'a>(t: &'a str, pipeline: &str) -> &'a str {
    let case = format!("{RECORDING}/{pipeline} ");
    t.lines()
        .find(|l| l.starts_with(&case))
        .unwrap_or_else(|| panic!("no line for {case}: {t}"))
}

// ---------------------------------------------------------- gate semantics

#[test]
fn an_empty_manifest_is_nothing_to_check_not_a_pass() {
    let r = Root::new("empty", &["kf5"]);
    r.write("golden/manifest.toml", "# no entries\n");
    for args in [&["check"][..], &["bless"], &["bless", "--accept"]] {
        r.refuses(
            args,
            2,
            &["golden/manifest.toml", "key `entry`", "nothing to check"],
        );
    }
}

#[test]
fn an_entry_with_no_pipeline_is_refused() {
    let r = Root::new("nopipe", &["kf5"]);
    r.write(
        "golden/manifest.toml",
        &format!("[[entry]]\nrecording = \"{RECORDING}\"\npipelines = []\n"),
    );
    r.refuses(
        &["check"],
        2,
        &[
            "golden/manifest.toml",
            "entry[0].pipelines",
            "lists no pipeline",
        ],
    );
}

#[test]
fn a_shard_with_no_case_says_how_many_cases_there_are() {
    let r = Root::new("shard", &["kf5", "kf4"]);
    r.refuses(
        &["check", "--shard", "200/200"],
        2,
        &["shard 200/200 holds no case: the corpus has 2 cases"],
    );
}

#[test]
fn profiling_a_pipeline_no_entry_lists_is_refused() {
    let r = Root::new("profile", &["kf5"]);
    r.refuses(
        &["profile", "--corpus", "--pipeline", "kf6"],
        2,
        &["golden/manifest.toml", "no entry lists pipeline kf6"],
    );
}

#[test]
fn bless_refuses_a_case_it_cannot_replay_and_writes_nothing_for_it() {
    let r = Root::new("bless", &["kf5"]);
    r.write(&format!("recordings/{RECORDING}.mcap"), "not an mcap file");
    fs::remove_file(r.path(&format!("golden/{RECORDING}/kf5.dbtrace"))).unwrap();
    for args in [&["bless"][..], &["bless", "--accept"]] {
        let t = r.refuses(
            args,
            2,
            &[&format!("{RECORDING}.mcap"), "cannot be blessed"],
        );
        assert!(t.contains(&format!("{RECORDING}/kf5")), "{t}");
    }
}

// ---------------------------------------------------------- golden headers

#[test]
fn each_stale_header_field_is_its_own_error_naming_file_and_field() {
    type Edit = fn(&mut StoredTrace);
    let cases: [(&str, Edit, &str); 6] = [
        (
            "recording",
            |g| g.header.recording = "elsewhere".into(),
            "is elsewhere",
        ),
        ("pipeline", |g| g.header.pipeline = "kf4".into(), "is kf4"),
        ("schema", |g| g.header.schema = 1, "is 1"),
        (
            "fields.omega_m.unit",
            |g| {
                let f = g.header.fields.iter_mut().find(|f| f.name == "omega_m");
                f.unwrap().unit = "furlong/fortnight".into();
            },
            "`furlong/fortnight`",
        ),
        (
            "fields.omega_m.format",
            |g| {
                let f = g.header.fields.iter_mut().find(|f| f.name == "omega_m");
                f.unwrap().format = "I20Q12".into();
            },
            "I20Q12",
        ),
        (
            "frames",
            |g| {
                // a shorter golden, consistent in itself
                let width = g.header.fields.len();
                g.header.frames -= 1;
                g.values.truncate(g.values.len() - width);
                g.header.trace_hash = trace_file::trace_hash(&g.values);
            },
            "the replay expects",
        ),
    ];
    let r = Root::new("header", &["kf5"]);
    let pristine = r.files();
    for (field, edit, found) in cases {
        let file = r.edit_golden("kf5", edit);
        let t = r.refuses(&["check"], 2, &[]);
        let line = case_line(&t, "kf5");
        assert!(
            line.contains(&file.display().to_string())
                && line.contains(&format!("header `{field}`"))
                && line.contains(found)
                && line.contains(&format!("drivebench bless {RECORDING} --accept")),
            "{field}: {line}"
        );
        for (p, bytes) in &pristine {
            fs::write(p, bytes).unwrap();
        }
    }
}

#[test]
fn calibration_hash_and_events_in_the_header_are_drift() {
    type Edit = fn(&mut StoredTrace);
    let cases: [(&str, Edit); 2] = [
        ("calibration_hash", |g| {
            g.header.calibration_hash = "0".repeat(16)
        }),
        ("events", |g| g.header.events += 7),
    ];
    for (field, edit) in cases {
        let r = Root::new(&format!("drift-{field}"), &["kf5"]);
        let file = r.edit_golden("kf5", edit);
        let before = r.files();
        let o = r.run(&["check", "--details"]);
        let t = text(&o);
        assert_eq!(o.status.code(), Some(1), "{field}: {t}");
        assert!(
            t.contains(&format!("header: {}: header `{field}`", file.display())),
            "{field}: {t}"
        );
        assert!(r.files() == before);
    }
}

#[test]
fn a_frame_count_no_file_could_hold_is_an_error_not_an_allocation() {
    let r = Root::new("frames", &["kf5"]);
    let file = r.path(&format!("golden/{RECORDING}/kf5.dbtrace"));
    let mut g = trace_file::read(&file).unwrap();
    g.header.frames = 1_000_000_000_000_000;
    fs::write(&file, trace_file::encode(&g.header, &g.values)).unwrap();
    let t = r.refuses(&["check"], 2, &[]);
    let line = case_line(&t, "kf5");
    assert!(
        line.contains(&file.display().to_string())
            && line.contains("claims 1000000000000000 frames"),
        "{line}"
    );
}

// ------------------------------------------------------- a changed recording

#[test]
fn a_changed_recording_is_an_input_problem_not_drift() {
    let r = Root::new("changed", &["kf5"]);
    let rec_file = r.path(&format!("recordings/{RECORDING}.mcap"));
    // a metadata record more: every sample the same, the file not
    let mut rec = drivebench::recording::read_mcap(&rec_file).unwrap();
    rec.metadata
        .entry("drivebench.bad_input".into())
        .or_default()
        .insert("edited".into(), "yes".into());
    drivebench::recording::write_mcap(&rec, &rec_file).unwrap();
    let golden = r.path(&format!("golden/{RECORDING}/kf5.dbtrace"));
    let t = r.refuses(&["check", "--details"], 2, &[]);
    let line = case_line(&t, "kf5");
    assert!(
        line.contains(&golden.display().to_string())
            && line.contains("recording changed since bless")
            && line.contains("recording_hash")
            && line.contains(&rec_file.display().to_string())
            && line.contains("not estimator drift"),
        "{line}"
    );
    assert!(!t.contains("drift in"), "{t}");
    // plain bless does not take it for drift
    r.refuses(
        &["bless", "--accept"],
        2,
        &["cannot be blessed", "recording changed since bless"],
    );
    // said deliberately, it is blessed
    let o = r.run(&["bless", "--accept", "--recording-changed"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert_eq!(r.run(&["check"]).status.code(), Some(0));
}

// ----------------------------------------------------------- stale headers

#[test]
fn bless_rewrites_a_stale_header_and_says_every_value_is_unchanged() {
    let r = Root::new("stale", &["kf5"]);
    let file = r.edit_golden("kf5", |g| {
        g.header.fields[0].unit = "stale".into();
        g.header.schema = 1;
        g.header.recording_hash.clear();
    });
    let o = r.run(&["bless", "--accept"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(
        text(&o).contains(&format!(
            "wrote {} (its header only: every value unchanged)",
            file.display()
        )),
        "{}",
        text(&o)
    );
    let shipped =
        trace_file::read(&cli::repo().join(format!("golden/{RECORDING}/kf5.dbtrace"))).unwrap();
    let now = trace_file::read(&file).unwrap();
    // every value and every header field as the shipped golden's
    assert_eq!(now.values, shipped.values);
    assert_eq!(now.header, shipped.header);
    assert!(now.header.made_from.is_some());
}

// ------------------------------------------------------------ calibrations

const KF5: &str = "calibrations/kf5-thesis.toml";

#[test]
fn an_unknown_calibration_schema_is_refused() {
    let r = Root::new("schema", &["kf5"]);
    r.replace(KF5, "schema_version = 2", "schema_version = 7");
    let t = r.refuses(&["check"], 2, &[]);
    let line = case_line(&t, "kf5");
    assert!(
        line.contains("kf5-thesis.toml")
            && line.contains("meta.schema_version")
            && line.contains("calibration schema 7"),
        "{line}"
    );
}

#[test]
fn contradicting_redundant_calibration_entries_are_refused_naming_both() {
    let edits: [(&str, &str, [&str; 2]); 8] = [
        (
            "estimator_period_s = 0.001",
            "estimator_period_s = 0.002",
            ["meta.estimator_period_s", "the 1 ms the prediction rows"],
        ),
        (
            "steps_per_second = 1000",
            "steps_per_second = 999",
            ["kf.steps_per_second", "1 / meta.estimator_period_s"],
        ),
        (
            "correction_period_s = 0.005",
            "correction_period_s = 4.005",
            ["meta.correction_period_s", "kf.gain.correction_steps"],
        ),
        (
            "correction_steps = 5",
            "correction_steps = 4",
            ["meta.correction_period_s", "kf.gain.correction_steps"],
        ),
        (
            "reset_stationary_iterations = 400",
            "reset_stationary_iterations = 401",
            ["rls.reset_stationary_iterations", "rls.reset_stationary_s"],
        ),
        (
            "reset_stationary_s = 2.0",
            "reset_stationary_s = 3.0",
            ["rls.reset_stationary_iterations", "rls.reset_stationary_s"],
        ),
        (
            "cutoff_hz = 10.0",
            "cutoff_hz = 12.0",
            ["rls.prefilter.b0", "rls.prefilter.cutoff_hz"],
        ),
        (
            "gain_rate = \"1ms\"",
            "gain_rate = \"5ms\"",
            ["meta.gain_rate", "kf.gain.rate"],
        ),
    ];
    let r = Root::new("contradict", &["kf5"]);
    let pristine = fs::read_to_string(r.path(KF5)).unwrap();
    for (from, to, [a, b]) in edits {
        r.replace(KF5, from, to);
        let t = r.refuses(&["check"], 2, &[]);
        let line = case_line(&t, "kf5");
        assert!(
            line.contains("kf5-thesis.toml")
                && line.contains(&format!("`{a}`"))
                && line.contains(b)
                && line.contains("contradict"),
            "{to}: {line}"
        );
        r.write(KF5, &pristine);
    }
    // a share per step that is not 1 / steps, raw and value consistent
    let mut cal =
        drivebench::design::calibration::Calibration::load(&r.path(KF5)).expect("shipped loads");
    let m = &mut cal.kf.gain.share_per_step;
    m.raw += 1;
    m.value = m.format.to_f64(m.raw);
    cal.save(&r.path(KF5)).unwrap();
    let t = r.refuses(&["check"], 2, &[]);
    let line = case_line(&t, "kf5");
    assert!(
        line.contains("`kf.gain.share_per_step`") && line.contains("kf.gain.correction_steps"),
        "{line}"
    );
}

use crate::mcap_bytes;
use mcap_bytes::{first, put_u64, refresh_crcs, top_records};

// ------------------------------------------------------------- recordings
//
// Each class corrupts the shipped recording and replays it through the
// real binary; the strict reader (src/recording/mcap_reader.rs) must refuse
// it, naming the file and the record and its byte offset, or the channel
// and the time, and `-o` must leave nothing behind.

/// The shipped recording's bytes.
fn shipped() -> Vec<u8> {
    fs::read(cli::repo().join(format!("recordings/{RECORDING}.mcap"))).unwrap()
}

/// The shipped recording decoded, edited, and written again by drivebench.
fn rewritten(edit: impl FnOnce(&mut drivebench::recording::Recording)) -> Vec<u8> {
    let path = cli::repo().join(format!("recordings/{RECORDING}.mcap"));
    let mut rec = drivebench::recording::read_mcap(&path).unwrap();
    edit(&mut rec);
    drivebench::recording::to_mcap_bytes(&rec, &path).unwrap()
}

fn channel<'a>(
    rec: &'a mut drivebench::recording::Recording,
    topic: &str,
) -> &'a mut drivebench::recording::Channel {
    rec.channels.iter_mut().find(|c| c.topic == topic).unwrap()
}

/// A short recording written by the stock `mcap` writer (CRCs on) with
/// the given Hall payload at t = 0 and valid torque demands.
fn stock_with_hall(hall: &str) -> Vec<u8> {
    use drivebench::recording::schema::{self, HALL, TORQUE_DEMAND};
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .create(std::io::Cursor::new(Vec::new()))
        .unwrap();
    let mut ids = Vec::new();
    for (topic, period) in [(TORQUE_DEMAND, "1000000"), (HALL, "5000000")] {
        let spec = schema::spec(topic).unwrap();
        let sid = w
            .add_schema(
                spec.schema_name,
                "jsonschema",
                spec.json_schema().as_bytes(),
            )
            .unwrap();
        let mut meta = BTreeMap::new();
        meta.insert("period_ns".to_string(), period.to_string());
        ids.push(w.add_channel(sid, topic, "json", &meta).unwrap());
    }
    let msg = |w: &mut mcap::Writer<_>, id, t: u64, data: &str| {
        let h = mcap::records::MessageHeader {
            channel_id: id,
            sequence: 0,
            log_time: t,
            publish_time: t,
        };
        w.write_to_known_channel(&h, data.as_bytes()).unwrap();
    };
    for k in 0..5u64 {
        msg(&mut w, ids[0], k * 1_000_000, r#"{"torque_nm":1.0}"#);
    }
    msg(&mut w, ids[1], 0, hall);
    w.finish().unwrap();
    w.into_inner().into_inner()
}

/// Every class of corrupted recording, with what its message must name.
fn corrupted_recordings() -> Vec<(&'static str, Vec<u8>, Vec<String>)> {
    use drivebench::recording::schema::{DRIVER, HALL, TORQUE_DEMAND};
    let good = shipped();
    let n = good.len();
    let footer = n - 8 - 29;
    let chunk = first(&good, 0x06);
    let data_end = first(&good, 0x0F);
    let at = |what: &str, off: usize| vec![format!("{what} at byte {off}")];
    let mut v: Vec<(&'static str, Vec<u8>, Vec<String>)> = vec![
        ("empty file", Vec::new(), vec!["not an MCAP file".into()]),
        (
            "not MCAP at all",
            b"time,torque\n0,1\n".to_vec(),
            vec!["not an MCAP file".into()],
        ),
        (
            "truncated in the middle",
            good[..n / 2].to_vec(),
            vec!["truncated".into()],
        ),
        (
            "truncated by one byte",
            good[..n - 1].to_vec(),
            vec!["no closing magic".into()],
        ),
        (
            "bytes appended after the closing magic",
            [&good[..], b"xx"].concat(),
            vec!["no closing magic".into()],
        ),
    ];
    let mut b = good.clone();
    b[chunk + 200] ^= 0x10;
    v.push((
        "one bit flipped inside a compressed chunk",
        b,
        at("DataEnd", data_end),
    ));
    let mut b = good.clone();
    b[data_end + 9] ^= 1;
    v.push(("data-section CRC wrong", b, at("DataEnd", data_end)));
    let mut b = good.clone();
    b[data_end + 9..data_end + 13].fill(0);
    v.push(("data-section CRC written as 0", b, vec!["CRC is 0".into()]));
    let mut b = good.clone();
    b[footer + 25] ^= 1;
    v.push(("summary CRC wrong", b, at("Footer", footer)));
    let mut b = good.clone();
    b[chunk + 9 + 24] ^= 1;
    refresh_crcs(&mut b);
    v.push((
        "chunk CRC wrong (outer CRCs consistent)",
        b,
        at("Chunk", chunk),
    ));
    let mut b = good.clone();
    put_u64(&mut b, chunk + 1, u64::MAX - 3);
    refresh_crcs(&mut b);
    v.push((
        "record length near u64::MAX",
        b,
        vec![format!("byte {chunk}"), "runs past the end".into()],
    ));
    let mut b = good.clone();
    put_u64(&mut b, chunk + 9 + 16, 1 << 40);
    refresh_crcs(&mut b);
    v.push(("chunk claims 1 TiB uncompressed", b, at("Chunk", chunk)));
    let mut b = good.clone();
    let ix = first(&b, 0x0D);
    put_u64(&mut b, ix + 9, 1 << 50);
    refresh_crcs(&mut b);
    v.push((
        "metadata index offset past the end of the file",
        b,
        at("MetadataIndex", ix),
    ));
    let mut b = good.clone();
    put_u64(&mut b, footer + 9, u64::MAX);
    v.push(("summary start past the footer", b, at("Footer", footer)));
    let mut b = good.clone();
    put_u64(&mut b, footer + 9, 0);
    v.push(("no summary section", b, vec!["no summary".into()]));
    let rec = |what: &'static str,
               names: &[&str],
               edit: Box<dyn FnOnce(&mut drivebench::recording::Recording)>| {
        (
            what,
            rewritten(edit),
            names.iter().map(|s| s.to_string()).collect(),
        )
    };
    v.push(rec(
        "Hall channel starts 1,000 s after the torque channel",
        &[HALL, "starts late: 1000.000 s"],
        Box::new(|r| {
            for t in &mut channel(r, HALL).times_ns {
                *t += 1_000_000_000_000;
            }
        }),
    ));
    v.push(rec(
        "Hall channel ends 1 s early",
        &[HALL, "ends early"],
        Box::new(|r| {
            let c = channel(r, HALL);
            let keep = c.len() - 200;
            c.times_ns.truncate(keep);
            c.values.truncate(keep * 3);
        }),
    ));
    v.push(rec(
        "missing required channel",
        &[HALL, "missing channel"],
        Box::new(|r| r.channels.retain(|c| c.topic != HALL)),
    ));
    v.push(rec(
        "torque channel and Hall channel swapped",
        &[HALL, "rate mismatch: declared period 1000000 ns"],
        Box::new(|r| {
            let (a, b) = (
                r.channels
                    .iter()
                    .position(|c| c.topic == TORQUE_DEMAND)
                    .unwrap(),
                r.channels.iter().position(|c| c.topic == HALL).unwrap(),
            );
            r.channels[a].topic = HALL.into();
            r.channels[b].topic = TORQUE_DEMAND.into();
        }),
    ));
    v.push(rec(
        "duplicate timestamp",
        &[TORQUE_DEMAND, "duplicate timestamp", "t = 0.010000"],
        Box::new(|r| {
            channel(r, TORQUE_DEMAND).times_ns[11] = 10_000_000;
        }),
    ));
    v.push(rec(
        "timestamp going backwards",
        &[TORQUE_DEMAND, "backwards", "t = 0.009500"],
        Box::new(|r| {
            channel(r, TORQUE_DEMAND).times_ns[11] = 9_500_000;
        }),
    ));
    v.push(rec(
        "a gap of dropped samples",
        &[TORQUE_DEMAND, "gap of 3.000 ms", "t = 0.013000"],
        Box::new(|r| {
            let c = channel(r, TORQUE_DEMAND);
            for t in &mut c.times_ns[11..] {
                *t += 2_000_000;
            }
        }),
    ));
    v.push(rec(
        "a timestamp jump to i64::MAX",
        &[TORQUE_DEMAND, "beyond 2^62 ns"],
        Box::new(|r| {
            let c = channel(r, TORQUE_DEMAND);
            let last = c.times_ns.len() - 1;
            c.times_ns[last] = i64::MAX;
        }),
    ));
    v.push(rec(
        "a 1 s gap two minutes before 2^62 ns (no wrap)",
        &[TORQUE_DEMAND, "gap of 1000.000 ms"],
        Box::new(|r| {
            for c in &mut r.channels {
                for t in &mut c.times_ns {
                    *t += (1 << 62) - 120_000_000_000;
                }
            }
            let c = channel(r, TORQUE_DEMAND);
            for t in &mut c.times_ns[20..] {
                *t += 999_000_000;
            }
        }),
    ));
    v.push(rec(
        "samples faster than the declared rate",
        &[HALL, "rate mismatch", "t = 0.001000"],
        Box::new(|r| {
            let c = channel(r, HALL);
            for (k, t) in c.times_ns.iter_mut().enumerate() {
                *t = k as i64 * 1_000_000;
            }
        }),
    ));
    v.push(rec(
        "a negative edge count",
        &[HALL, "edges is -2, outside 0..="],
        Box::new(|r| {
            channel(r, HALL).values[3 * 7 + 1] = -2.0;
        }),
    ));
    v.push(rec(
        "a driver mode that is neither 0 nor 1",
        &[DRIVER, "mode is 2, outside 0..=1"],
        Box::new(|r| {
            channel(r, DRIVER).values[4 * 3] = 2.0;
        }),
    ));
    for (what, hall, name) in [
        (
            "a duplicate JSON key",
            r#"{"speed_rpm":0.0,"edges":1,"edges":2,"position_edges":0}"#,
            "duplicate key `edges`",
        ),
        (
            "a fractional edge count",
            r#"{"speed_rpm":0.0,"edges":1.5,"position_edges":0}"#,
            "edges to be an integer",
        ),
        (
            "a count beyond 64 bits",
            r#"{"speed_rpm":0.0,"edges":36893488147419103232,"position_edges":0}"#,
            "edges to be an integer",
        ),
        (
            "a number where a count belongs, in exponent form",
            r#"{"speed_rpm":0.0,"edges":1e2,"position_edges":0}"#,
            "edges to be an integer",
        ),
        (
            "a field the schema does not list",
            r#"{"speed_rpm":0.0,"edges":1,"position_edges":0,"rpm":1}"#,
            "`rpm` the schema does not list",
        ),
        (
            "a missing field",
            r#"{"speed_rpm":0.0,"edges":1}"#,
            "field position_edges missing",
        ),
        (
            "a string where a number belongs",
            r#"{"speed_rpm":"fast","edges":1,"position_edges":0}"#,
            "speed_rpm to be a finite number",
        ),
        (
            "a number too large for f64",
            r#"{"speed_rpm":1e999,"edges":1,"position_edges":0}"#,
            "not valid JSON",
        ),
        (
            "a message that is not JSON",
            r#"{"speed_rpm":0.0,"edges":1"#,
            "not valid JSON",
        ),
        (
            "a message that is a JSON array",
            r#"[0.0,1,0]"#,
            "a JSON object",
        ),
    ] {
        v.push((
            what,
            stock_with_hall(hall),
            vec![HALL.into(), "t = 0.000000".into(), name.into()],
        ));
    }
    v
}

#[test]
fn every_class_of_corrupted_recording_is_refused_by_replay() {
    let r = Root::new("mcap", &["kf5"]);
    let rec = r.path("bad.mcap");
    let rec_s = rec.to_str().unwrap().to_string();
    let out = r.path("out.dbtrace");
    let out_s = out.to_str().unwrap().to_string();
    let pq_s = r.path("out.parquet").to_str().unwrap().to_string();
    let cal = Calibration::load(&r.path("calibrations/kf5-thesis.toml")).unwrap();
    let classes = corrupted_recordings();
    assert!(classes.len() >= 35, "{} classes", classes.len());
    for (what, bytes, names) in classes {
        fs::write(&rec, &bytes).unwrap();
        let mut want: Vec<&str> = vec!["bad.mcap"];
        want.extend(names.iter().map(String::as_str));
        let t = r.refuses_exactly(&["replay", &rec_s, "-o", &out_s], 2, &want);
        assert!(!out.exists(), "{what}: -o left a file: {t}");
        assert!(!t.contains("panicked"), "{what}: {t}");
        // streamed, the error is the whole recording's reading's, word for
        // word (file, channel, time), whatever the replay writes
        let whole = drivebench::session::load_drive(&rec, &cal).unwrap_err();
        let whole = drivebench::report::error_chain(&whole);
        assert!(t.contains(&whole), "{what}: {whole} not in {t}");
        let html = r.path("html");
        let html_s = html.to_str().unwrap().to_string();
        let mut writers = vec![vec!["--html", html_s.as_str()]];
        if cfg!(feature = "parquet") {
            writers.push(vec!["-o", pq_s.as_str()]);
        }
        for w in writers {
            let mut args = vec!["replay", rec_s.as_str()];
            args.extend(w);
            let other = r.refuses_exactly(&args, 2, &want);
            assert_eq!(other, t, "{what}: {args:?}");
        }
    }
}

#[test]
fn truncation_at_every_record_boundary_is_refused_by_replay() {
    let r = Root::new("cuts", &["kf5"]);
    let good = shipped();
    let rec = r.path("cut.mcap");
    let rec_s = rec.to_str().unwrap().to_string();
    let mut cuts: Vec<usize> = top_records(&good).iter().map(|r| r.1).collect();
    cuts.push(good.len() - 8);
    for cut in cuts {
        fs::write(&rec, &good[..cut]).unwrap();
        r.refuses_exactly(&["replay", &rec_s], 2, &["cut.mcap"]);
    }
}

#[test]
fn a_corrupted_recording_fails_check_bless_and_add_as_input_not_drift() {
    let r = Root::new("flip", &["kf5"]);
    let mut b = shipped();
    let chunk = first(&b, 0x06);
    b[chunk + 300] ^= 0x01;
    let file = format!("recordings/{RECORDING}.mcap");
    fs::write(r.path(&file), &b).unwrap();
    let t = r.refuses(&["check"], 2, &[&file, "data section CRC mismatch"]);
    assert!(!t.contains("drift"), "{t}");
    r.refuses(&["bless", "--accept"], 2, &[&file, "CRC mismatch"]);
    let other = r.path("incoming.mcap");
    fs::write(&other, &b).unwrap();
    let other_s = other.to_str().unwrap().to_string();
    r.refuses(
        &["add", &other_s, "--name", "incoming"],
        2,
        &["incoming.mcap", "CRC mismatch"],
    );
    assert!(!r.path("recordings/incoming.mcap").exists());
}
