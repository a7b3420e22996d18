//! Host-side helpers every stage uses, none of them a stage: TOML files
//! read with errors naming file and key ([`config`]), files written
//! atomically ([`atomic_file`]), FNV-1a hashes ([`fnv`]), error chains as
//! text ([`error_text`]), float checks ([`num`]) and series spilled to an
//! unnamed temporary file for a second pass ([`spill`]), the streamed
//! XXH3 hash ([`xxh3`]).

pub mod atomic_file;
pub mod config;
pub mod error_text;
pub mod fnv;
pub mod num;
pub mod spill;
pub mod xxh3;

/// Whether the host runs the loops compiled for AVX2 (the `*_avx2`
/// functions of the summary and the hash; elsewhere than x86-64 those are
/// the plain loops, and this is false).
#[inline]
pub fn avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}
