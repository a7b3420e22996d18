//! The MCAP recording format: round trip, determinism, and the validating
//! reader's errors (file, channel, time).

use std::collections::BTreeMap;
use std::path::Path;

use drivebench::recording::schema::{self, HALL, TORQUE_DEMAND};
use drivebench::recording::{from_mcap_bytes, to_mcap_bytes, write_mcap, Channel, Recording};
use drivebench::synth::scenario::Scenario;
use drivebench::synth::{synthesise, synthesise_mcap};

use crate::cli;

const SC: &str = r#"
description = "short torque run"
duration_s = 0.5
seed = 9
[driver]
kind = "torque"
profile = [[0.0, 20.0]]
"#;

fn small() -> Recording {
    let sc = Scenario::from_toml_str(SC, Path::new("short.toml")).expect("valid scenario");
    synthesise(&sc, 9, None, |_| {}).expect("runs")
}

fn minimal(torque_times: &[i64], hall_times: &[i64]) -> Recording {
    let mut t = Channel::from_spec(schema::spec(TORQUE_DEMAND).expect("known"));
    for &x in torque_times {
        t.push(x, &[1.0]);
    }
    let mut h = Channel::from_spec(schema::spec(HALL).expect("known"));
    for &x in hall_times {
        h.push(x, &[100.0, 2.0, 5.0]);
    }
    Recording {
        channels: vec![t, h],
        metadata: BTreeMap::new(),
    }
}

fn err_of(bytes: &[u8]) -> String {
    from_mcap_bytes(bytes, Path::new("bad.mcap"))
        .expect_err("must be rejected")
        .to_string()
}

#[test]
fn round_trip_is_exact_and_carries_metadata() {
    let rec = small();
    let bytes = to_mcap_bytes(&rec, Path::new("x.mcap")).expect("writes");
    let back = from_mcap_bytes(&bytes, Path::new("x.mcap")).expect("reads");
    assert_eq!(back, rec);
    let run = &back.metadata["drivebench.run"];
    assert_eq!(run["seed"], "9");
    assert_eq!(run["drivebench_version"], env!("CARGO_PKG_VERSION"));
    assert!(back.metadata["drivebench.scenario"]["toml"].contains("short torque run"));
    assert!(back.metadata["drivebench.vehicle"]["toml"].contains("gear_ratio = 12.28"));
    // replay's view: torque demand per 1 ms tick and Hall speed per 5 ms
    let tq = back.torque_demand().expect("torque");
    let hs = back.hall_speed().expect("hall");
    assert_eq!(tq.times_ns.len(), 501);
    assert_eq!(hs.times_ns.len(), 101);
    assert_eq!(tq.times_ns[1] - tq.times_ns[0], 1_000_000);
    assert!(
        tq.values
            .iter()
            .all(|v| (v * 100.0 - (v * 100.0).round()).abs() < 1e-6),
        "0.01 Nm steps"
    );
    assert!(
        *hs.values.last().expect("samples") > 10.0,
        "the motor turns"
    );
}

#[test]
fn same_scenario_same_seed_same_bytes() {
    let a = to_mcap_bytes(&small(), Path::new("a")).expect("a");
    let b = to_mcap_bytes(&small(), Path::new("b")).expect("b");
    assert_eq!(a, b);
    let sc = Scenario::from_toml_str(SC, Path::new("short.toml")).expect("valid");
    let c = to_mcap_bytes(
        &synthesise(&sc, 10, None, |_| {}).expect("runs"),
        Path::new("c"),
    )
    .expect("c");
    assert_ne!(a, c, "another seed gives other noise");
}

#[test]
fn encoding_alongside_the_simulation_gives_the_same_bytes() {
    // several blocks (every 0.25 s) and two chunks (4 MiB each)
    let sc = Scenario::from_toml_str(
        &SC.replace("duration_s = 0.5", "duration_s = 12.3"),
        Path::new("long.toml"),
    )
    .expect("valid");
    let (rec, bytes) = synthesise_mcap(&sc, 9, None, |_| {}, Path::new("x")).expect("runs");
    let bytes = bytes.expect("encodes");
    assert_eq!(rec, synthesise(&sc, 9, None, |_| {}).expect("runs"));
    assert!(bytes == to_mcap_bytes(&rec, Path::new("x")).expect("writes"));
    let summary = mcap::read::Summary::read(&bytes)
        .expect("summary")
        .expect("present");
    assert!(summary.chunk_indexes.len() >= 2);
}

#[test]
fn the_file_is_standard_mcap() {
    let bytes = to_mcap_bytes(&small(), Path::new("x")).expect("writes");
    assert_eq!(&bytes[..8], b"\x89MCAP0\r\n");
    let summary = mcap::read::Summary::read(&bytes)
        .expect("summary")
        .expect("present");
    assert!(!summary.chunk_indexes.is_empty());
    for ci in &summary.chunk_indexes {
        assert_eq!(ci.compression, "zstd");
        assert!(!ci.message_index_offsets.is_empty(), "message indexes");
    }
    let mut topics: Vec<String> = summary.channels.values().map(|c| c.topic.clone()).collect();
    topics.sort();
    assert_eq!(topics.len(), 8);
    for c in summary.channels.values() {
        assert_eq!(c.message_encoding, "json");
        let s = c.schema.as_ref().expect("schema");
        assert_eq!(s.encoding, "jsonschema");
        let js: serde_json::Value = serde_json::from_slice(&s.data).expect("schema is JSON");
        assert_eq!(js["type"], "object");
    }
    // every message is plain JSON an ordinary reader can decode
    for m in mcap::MessageStream::new(&bytes).expect("stream") {
        let m = m.expect("message");
        let v: serde_json::Value = serde_json::from_slice(&m.data).expect("json");
        assert!(v.is_object());
    }
}

#[test]
fn write_is_atomic() {
    let dir = cli::TempDir::new("rec");
    let out = dir.join("x.mcap");
    let mut bad = small();
    bad.channels[0].values[3] = f64::NAN;
    let e = write_mcap(&bad, &out)
        .expect_err("NaN cannot be written")
        .to_string();
    assert!(
        e.contains("/drive/torque_demand") && e.contains("t = 0.003"),
        "{e}"
    );
    assert!(
        std::fs::read_dir(dir.path())
            .expect("list")
            .next()
            .is_none(),
        "nothing left behind"
    );
    write_mcap(&small(), &out).expect("writes");
    assert!(out.exists());
}

#[test]
fn truncated_or_corrupt_files_are_rejected() {
    let bytes = to_mcap_bytes(&small(), Path::new("x")).expect("writes");
    for cut in [10, bytes.len() / 2, bytes.len() - 5] {
        let e = err_of(&bytes[..cut]);
        assert!(
            e.contains("bad.mcap") && (e.contains("truncated") || e.contains("corrupt")),
            "{e}"
        );
    }
    // flip a byte inside the first chunk's compressed data: CRC or zstd fails
    let mut c = bytes.clone();
    let mid = 400.min(c.len() / 3);
    c[mid] ^= 0x5a;
    let e = err_of(&c);
    assert!(e.contains("bad.mcap"), "{e}");
    assert!(err_of(b"not an mcap file at all").contains("bad.mcap"));
}

#[test]
fn missing_channels_are_named() {
    let mut r = minimal(&[0, 1_000_000], &[0, 5_000_000]);
    r.channels.remove(1);
    let bytes = to_mcap_bytes(&r, Path::new("x")).expect("writes");
    let e = err_of(&bytes);
    assert!(
        e.contains("/sensors/hall") && e.contains("missing channel"),
        "{e}"
    );
}

#[test]
fn timestamps_are_checked_per_channel() {
    let ok = minimal(&[0, 1_000_000, 2_000_000], &[0, 5_000_000]);
    from_mcap_bytes(
        &to_mcap_bytes(&ok, Path::new("x")).expect("w"),
        Path::new("x"),
    )
    .expect("valid");
    let cases: [(&[i64], &str, &str); 4] = [
        (
            &[0, 1_000_000, 1_000_000],
            "duplicate timestamp",
            "t = 0.001000",
        ),
        (
            &[0, 1_000_000, 2_000_000, 1_500_000],
            "backwards",
            "t = 0.001500",
        ),
        (
            &[0, 1_000_000, 5_000_000],
            "gap of 4.000 ms",
            "t = 0.005000",
        ),
        (&[0, 500_000, 1_000_000], "rate mismatch", "t = 0.000500"),
    ];
    for (times, what, when) in cases {
        let r = minimal(times, &[0, 5_000_000]);
        let e = err_of(&to_mcap_bytes(&r, Path::new("x")).expect("writes"));
        assert!(
            e.contains("/drive/torque_demand") && e.contains(what) && e.contains(when),
            "{what}: {e}"
        );
    }
}

/// Writes an MCAP by hand with the given torque-demand schema name and
/// message payloads (plus a valid Hall channel).
fn hand_made(schema_name: &str, payloads: &[&str]) -> Vec<u8> {
    hand_made_with_hall(
        schema_name,
        payloads,
        r#"{"speed_rpm":0.0,"edges":0,"position_edges":0}"#,
    )
}

/// [`hand_made`] with the Hall message at t = 0 given too.
fn hand_made_with_hall(schema_name: &str, payloads: &[&str], hall: &str) -> Vec<u8> {
    let spec = schema::spec(TORQUE_DEMAND).expect("known");
    let torque = (schema_name, "jsonschema", spec.json_schema(), "json");
    let payloads: Vec<&[u8]> = payloads.iter().map(|p| p.as_bytes()).collect();
    hand_made_as(torque, &payloads, hall)
}

/// An MCAP written by the `mcap` crate: a torque-demand channel with the
/// schema (name, schema encoding, text) and message encoding given, its
/// messages every 1 ms, and a JSON Hall channel with one message at t = 0.
fn hand_made_as(
    (name, schema_encoding, text, message_encoding): (&str, &str, String, &str),
    payloads: &[&[u8]],
    hall: &str,
) -> Vec<u8> {
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .create(std::io::Cursor::new(Vec::new()))
        .expect("writer");
    let sid = w
        .add_schema(name, schema_encoding, text.as_bytes())
        .expect("schema");
    let mut meta = BTreeMap::new();
    meta.insert("period_ns".to_string(), "1000000".to_string());
    let cid = w
        .add_channel(sid, TORQUE_DEMAND, message_encoding, &meta)
        .expect("channel");
    let hs = schema::spec(HALL).expect("known");
    let hsid = w
        .add_schema(hs.schema_name, "jsonschema", hs.json_schema().as_bytes())
        .expect("schema");
    meta.insert("period_ns".to_string(), "5000000".to_string());
    let hid = w.add_channel(hsid, HALL, "json", &meta).expect("channel");
    for (i, p) in payloads.iter().enumerate() {
        let t = i as u64 * 1_000_000;
        let h = mcap::records::MessageHeader {
            channel_id: cid,
            sequence: i as u32,
            log_time: t,
            publish_time: t,
        };
        w.write_to_known_channel(&h, p).expect("message");
    }
    let h = mcap::records::MessageHeader {
        channel_id: hid,
        sequence: 0,
        log_time: 0,
        publish_time: 0,
    };
    w.write_to_known_channel(&h, hall.as_bytes())
        .expect("message");
    w.finish().expect("finish");
    w.into_inner().into_inner()
}

#[test]
fn unknown_schemas_and_bad_values_are_rejected() {
    let good = hand_made(
        "drivebench.TorqueDemand",
        &[r#"{"torque_nm":1.0}"#, r#"{"torque_nm":2.0}"#],
    );
    from_mcap_bytes(&good, Path::new("x")).expect("the hand-made file is valid");
    let e = err_of(&hand_made("foo.Bar", &[r#"{"torque_nm":1.0}"#]));
    assert!(
        e.contains("/drive/torque_demand") && e.contains("unknown schema `foo.Bar`"),
        "{e}"
    );
    for (payload, what) in [
        (r#"{"torque_nm":NaN}"#, "not valid JSON"),
        (r#"{"torque_nm":null}"#, "to be a finite number"),
        (r#"{"torque_nm":1e999}"#, "JSON"),
        (r#"{"torque_nm":"1.0"}"#, "to be a finite number"),
        (r#"{"torq":1.0}"#, "field `torq` the schema does not list"),
        (r#"{}"#, "field torque_nm missing"),
        (r#"[1.0]"#, "expected a JSON object"),
    ] {
        let e = err_of(&hand_made(
            "drivebench.TorqueDemand",
            &[r#"{"torque_nm":1.0}"#, payload],
        ));
        assert!(
            e.contains("/drive/torque_demand") && e.contains("t = 0.001000") && e.contains(what),
            "{payload}: {e}"
        );
    }
}

use crate::mcap_bytes::{first, put_u64, refresh_crcs, top_records};

// ---------------------------------------------------------------------------
// Integrity: the strict reader (src/recording/mcap_reader.rs).

/// A small recording with metadata, as drivebench writes it.
fn small_bytes() -> Vec<u8> {
    let mut r = minimal(
        &(0..21).map(|k| k * 1_000_000).collect::<Vec<_>>(),
        &(0..5).map(|k| k * 5_000_000).collect::<Vec<_>>(),
    );
    let mut m = BTreeMap::new();
    m.insert("kind".to_string(), "test".to_string());
    r.metadata.insert("drivebench.run".to_string(), m);
    to_mcap_bytes(&r, Path::new("x")).expect("writes")
}

#[test]
fn every_single_bit_flip_is_refused() {
    let good = small_bytes();
    from_mcap_bytes(&good, Path::new("x")).expect("the original reads");
    let mut accepted = Vec::new();
    for bit in 0..good.len() * 8 {
        let mut b = good.clone();
        b[bit / 8] ^= 1 << (bit % 8);
        if from_mcap_bytes(&b, Path::new("bad.mcap")).is_ok() {
            accepted.push(bit);
        }
    }
    assert!(
        accepted.is_empty(),
        "{} of {} single-bit flips were accepted, first at bit {:?}",
        accepted.len(),
        good.len() * 8,
        accepted.first()
    );
}

#[test]
fn every_crc_is_checked_and_named() {
    let good = small_bytes();
    // the data-section CRC
    let data_end = first(&good, 0x0F);
    let mut b = good.clone();
    b[data_end + 9] ^= 1;
    let e = err_of(&b);
    assert!(
        e.contains("bad.mcap")
            && e.contains(&format!("DataEnd at byte {data_end}"))
            && e.contains("CRC mismatch"),
        "{e}"
    );
    // the summary CRC
    let mut b = good.clone();
    let footer = b.len() - 8 - 29;
    b[footer + 25] ^= 1;
    let e = err_of(&b);
    assert!(
        e.contains(&format!("Footer at byte {footer}")) && e.contains("summary CRC mismatch"),
        "{e}"
    );
    // a chunk's CRC, with the outer CRCs made to agree with the edit
    let chunk = first(&good, 0x06);
    let mut b = good.clone();
    b[chunk + 9 + 24] ^= 1; // the chunk's uncompressed CRC
    refresh_crcs(&mut b);
    let e = err_of(&b);
    assert!(
        e.contains(&format!("Chunk at byte {chunk}")) && e.contains("CRC mismatch"),
        "{e}"
    );
    // a CRC written as 0 (not computed) is not accepted either
    let mut b = good.clone();
    b[chunk + 9 + 24..chunk + 9 + 28].fill(0);
    refresh_crcs(&mut b);
    let e = err_of(&b);
    assert!(e.contains("CRC is 0"), "{e}");
}

#[test]
fn lengths_and_offsets_are_bounded_before_allocating() {
    let good = small_bytes();
    let chunk = first(&good, 0x06);
    // a record length near u64::MAX
    let mut b = good.clone();
    put_u64(&mut b, chunk + 1, u64::MAX - 3);
    refresh_crcs(&mut b);
    let e = err_of(&b);
    assert!(
        e.contains(&format!("byte {chunk}")) && e.contains("runs past the end"),
        "{e}"
    );
    // a chunk that claims a huge uncompressed size
    let mut b = good.clone();
    put_u64(&mut b, chunk + 9 + 16, 1 << 40);
    refresh_crcs(&mut b);
    let e = err_of(&b);
    assert!(
        e.contains(&format!("Chunk at byte {chunk}")) && e.contains("limit"),
        "{e}"
    );
    // a chunk that claims more than it decompresses to
    let mut b = good.clone();
    let size = u64::from_le_bytes(b[chunk + 25..chunk + 33].try_into().unwrap());
    put_u64(&mut b, chunk + 9 + 16, size + 1);
    refresh_crcs(&mut b);
    let e = err_of(&b);
    assert!(e.contains(&format!("Chunk at byte {chunk}")), "{e}");
    // a metadata index pointing past the end of the file
    let mut b = good.clone();
    let ix = first(&b, 0x0D);
    put_u64(&mut b, ix + 9, 1 << 50);
    refresh_crcs(&mut b);
    let e = err_of(&b);
    assert!(e.contains(&format!("MetadataIndex at byte {ix}")), "{e}");
    // a summary start past the footer
    let mut b = good.clone();
    let footer = b.len() - 8 - 29;
    put_u64(&mut b, footer + 9, u64::MAX);
    let e = err_of(&b);
    assert!(e.contains("summary start") && e.contains("outside"), "{e}");
}

#[test]
fn truncation_at_every_record_boundary_is_refused() {
    let good = small_bytes();
    let mut cuts: Vec<usize> = top_records(&good).iter().flat_map(|r| [r.1, r.2]).collect();
    cuts.extend([0, 7, 8, good.len() - 8, good.len() - 1]);
    for cut in cuts.into_iter().filter(|&c| c < good.len()) {
        let e = err_of(&good[..cut]);
        assert!(e.contains("bad.mcap"), "cut at {cut}: {e}");
    }
}

#[test]
fn timestamps_far_apart_do_not_wrap() {
    let r = minimal(&[0, drivebench::recording::MAX_TIME_NS], &[0]);
    let e = err_of(&to_mcap_bytes(&r, Path::new("x")).expect("writes"));
    assert!(
        e.contains("/drive/torque_demand") && e.contains("gap of"),
        "{e}"
    );
}

#[test]
fn a_channel_that_starts_late_is_named() {
    let r = minimal(
        &(0..11).map(|k| k * 1_000_000).collect::<Vec<_>>(),
        &[1_000_000_000_000, 1_000_005_000_000],
    );
    let e = err_of(&to_mcap_bytes(&r, Path::new("x")).expect("writes"));
    assert!(
        e.contains("/sensors/hall")
            && e.contains("starts late: 1000.000 s after /drive/torque_demand"),
        "{e}"
    );
    let r = minimal(
        &[0, 1_000_000, 2_000_000],
        &(0..5).map(|k| k * 5_000_000).collect::<Vec<_>>(),
    );
    let e = err_of(&to_mcap_bytes(&r, Path::new("x")).expect("writes"));
    assert!(
        e.contains("/drive/torque_demand") && e.contains("ends early"),
        "{e}"
    );
}

#[test]
fn counts_are_integers_in_range_and_keys_are_unique() {
    for (hall, what) in [
        (
            r#"{"speed_rpm":0.0,"edges":-1,"position_edges":0}"#,
            "edges is -1, outside 0..=",
        ),
        (
            r#"{"speed_rpm":0.0,"edges":1.5,"position_edges":0}"#,
            "to be an integer",
        ),
        (
            r#"{"speed_rpm":0.0,"edges":2,"edges":3,"position_edges":0}"#,
            "duplicate key `edges`",
        ),
        (
            r#"{"speed_rpm":0.0,"speed_rpm":1.0,"edges":2,"position_edges":0}"#,
            "duplicate key `speed_rpm`",
        ),
        (
            r#"{"speed_rpm":0.0,"edges":18446744073709551616,"position_edges":0}"#,
            "to be an integer",
        ),
    ] {
        let e = err_of(&hand_made_with_hall(
            "drivebench.TorqueDemand",
            &[r#"{"torque_nm":1.0}"#],
            hall,
        ));
        assert!(
            e.contains("bad.mcap")
                && e.contains("/sensors/hall")
                && e.contains("t = 0.000000")
                && e.contains(what),
            "{hall}: {e}"
        );
    }
}

/// A torque channel in CDR (`ros2msg` schema) beside a JSON Hall channel:
/// the reader takes either encoding per channel, and names file, channel
/// and time for a CDR message of the wrong length or an odd value.
fn hand_made_cdr(payloads: &[&[u8]]) -> Vec<u8> {
    use drivebench::recording::cdr;
    let spec = schema::spec(TORQUE_DEMAND).expect("known");
    let torque = (
        cdr::schema_name(spec),
        cdr::SCHEMA_ENCODING,
        cdr::schema_text(spec),
        cdr::MESSAGE_ENCODING,
    );
    hand_made_as(
        (&torque.0, torque.1, torque.2, torque.3),
        payloads,
        r#"{"speed_rpm":0.0,"edges":0,"position_edges":0}"#,
    )
}

#[test]
fn cdr_channels_read_beside_json_ones_and_odd_messages_are_refused() {
    let torque = |v: f64| {
        let mut m = vec![0, 1, 0, 0];
        m.extend_from_slice(&v.to_le_bytes());
        m
    };
    let (a, b) = (torque(1.25), torque(-3.5));
    let rec = from_mcap_bytes(&hand_made_cdr(&[&a, &b]), Path::new("x")).expect("valid");
    assert_eq!(rec.torque_demand().expect("torque").values, [1.25, -3.5]);
    let mut nan = b.clone();
    nan[4..].copy_from_slice(&f64::NAN.to_le_bytes());
    let mut be = b.clone();
    be[1] = 0;
    for (bad, what) in [
        (
            &b[..11],
            "CDR message truncated: 11 bytes, the schema's layout is 12",
        ),
        (&[&b[..], &[0]].concat()[..], "CDR message too long"),
        (&nan[..], "field torque_nm: NaN is not a finite number"),
        (&be[..], "big-endian"),
    ] {
        let e = err_of(&hand_made_cdr(&[&a, bad]));
        assert!(
            e.starts_with("bad.mcap: channel /drive/torque_demand: at t = 0.001000 s: ")
                && e.contains(what),
            "{what}: {e}"
        );
    }
}

/// A CDR recording: the stock reader (the `mcap` crate) sees `ros2msg`
/// schemas and `cdr` messages, and drivebench reads back the recording
/// the JSON encoding gives.
#[test]
fn a_cdr_recording_is_the_json_recording_in_a_third_of_the_message_bytes() {
    use drivebench::recording::{to_mcap_bytes_as, Encoding};
    let rec = small();
    let json = to_mcap_bytes(&rec, Path::new("j")).expect("json");
    let cdr = to_mcap_bytes_as(&rec, Path::new("c"), Encoding::Cdr).expect("cdr");
    let back = from_mcap_bytes(&cdr, Path::new("c")).expect("reads");
    assert!(back == from_mcap_bytes(&json, Path::new("j")).expect("reads"));
    let (mut bytes_json, mut bytes_cdr) = (0, 0);
    for (m, total) in [(&json, &mut bytes_json), (&cdr, &mut bytes_cdr)] {
        for msg in mcap::MessageStream::new(m).expect("stock reader") {
            let msg = msg.expect("message");
            *total += msg.data.len();
            let enc = if std::ptr::eq(m, &cdr) {
                ("cdr", "ros2msg")
            } else {
                ("json", "jsonschema")
            };
            assert_eq!(msg.channel.message_encoding, enc.0);
            assert_eq!(msg.channel.schema.as_ref().expect("schema").encoding, enc.1);
        }
    }
    assert!(
        bytes_cdr * 5 < bytes_json * 2,
        "{bytes_cdr} vs {bytes_json}"
    );
}
