//! A replay's estimates written beside the channels of its recording
//! (`replay -o FILE.mcap`, for Foxglove; `docs/replay-output.md`).

use std::collections::BTreeMap;
use std::path::Path;

use crate::firmware::frame::Format;
use crate::firmware::{kf, rls};
use crate::recording::{schema, Channel, Recording};
use crate::session::Session;

/// One field of the fixed-point trace over all frames, in its units.
fn column(s: &Session, name: &str) -> Option<Vec<f64>> {
    let t = &s.fixed.trace;
    let j = t.field(name)?;
    let scale = match t.fields[j].format {
        Format::Q(q) => 1.0 / (1u64 << q) as f64,
        Format::Count | Format::Flag => 1.0,
    };
    Some(t.column(j).map(|v| v as f64 * scale).collect())
}

/// The recording's channels (without any estimates an earlier replay
/// wrote) plus this replay's: `/estimate/speed` every frame, at the time
/// the frame's estimate is for (`replay::frame_time_ns`), with the field
/// names of `/truth/drivetrain`; and for a pipeline with a mass estimator
/// `/estimate/mass` every 10 frames with `/truth/vehicle`'s `mass_kg`.
/// A `drivebench.replay` metadata record says what made them.
pub fn with_estimates(mut rec: Recording, s: &Session, calibration: &Path) -> Recording {
    rec.channels
        .retain(|c| c.topic != schema::ESTIMATE_SPEED && c.topic != schema::ESTIMATE_MASS);
    let frames = s.fixed.trace.frames();
    let t0 = s.drive.inputs.t0_ns;
    let time = |k: usize| crate::replay::frame_time_ns(t0, k);
    let per_mps = s.calibration.units.motor_rpm_per_vehicle_mps;
    let spec = |topic| schema::spec(topic).expect("a drivebench channel");
    if let (Some(omega), Some(v)) = (column(s, kf::OMEGA_M), column(s, kf::V_V)) {
        let mut c = Channel::from_spec(spec(schema::ESTIMATE_SPEED));
        for k in 0..frames {
            c.push(time(k), &[omega[k], v[k] / per_mps]);
        }
        rec.channels.push(c);
    }
    if let (Some(selected), Some(flag), Some(rls)) = (
        column(s, rls::SELECTED_MASS.name),
        column(s, rls::MASS_SELECTED.name),
        column(s, rls::RLS_MASS.name),
    ) {
        let mut c = Channel::from_spec(spec(schema::ESTIMATE_MASS));
        for k in (0..frames).step_by(10) {
            c.push(time(k), &[selected[k], flag[k], rls[k]]);
        }
        rec.channels.push(c);
    }
    rec.metadata.insert(
        "drivebench.replay".to_string(),
        BTreeMap::from([
            ("pipeline".to_string(), s.pipeline.name().to_string()),
            ("calibration".to_string(), calibration.display().to_string()),
            (
                "calibration_hash".to_string(),
                s.header.calibration_hash.clone(),
            ),
            ("trace_hash".to_string(), s.header.trace_hash.clone()),
            (
                "recording_hash".to_string(),
                s.header.recording_hash.clone(),
            ),
            (
                "tool".to_string(),
                format!("drivebench {}", env!("CARGO_PKG_VERSION")),
            ),
        ]),
    );
    rec
}
