//! Host-side helpers every stage uses, none of them a stage: TOML files
//! read with errors naming file and key ([`config`]), files written
//! atomically ([`atomic_file`]), FNV-1a hashes ([`fnv`]), error chains as
//! text ([`error_text`]), float checks ([`num`]) and series spilled to an
//! unnamed temporary file for a second pass ([`spill`]).

pub mod atomic_file;
pub mod config;
pub mod error_text;
pub mod fnv;
pub mod num;
pub mod spill;
pub mod xxh3;
