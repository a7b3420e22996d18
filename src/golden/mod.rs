//! Golden outputs: the trace file format and the comparison with a replay.

pub mod compare;
pub mod trace_file;
