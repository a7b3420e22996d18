//! Removing an entry from the corpus (`drivebench remove`): the undo of
//! [`crate::corpus::add`]. The manifest entry goes first, then what `add`,
//! `bless` and the snapshot step made for it: `recordings/NAME.mcap` and
//! its `NAME.origin.toml` sidecar, `golden/NAME/` and
//! `golden/snapshots/NAME.snap`. A scenario file is kept.

use std::path::{Path, PathBuf};

use crate::corpus::{Corpus, MANIFEST};

fn removed(path: &Path, result: std::io::Result<()>) -> Result<bool, String> {
    match result {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(false),
        Err(e) => Err(format!("{}: cannot remove: {e}", path.display())),
    }
}

/// What [`remove`] did, as it did it.
#[derive(Debug)]
pub enum Removed<'a> {
    /// The entry left the manifest (this file).
    Entry(&'a Path),
    /// A file deleted.
    File(&'a Path),
    /// The entry's golden directory deleted.
    Goldens(&'a Path),
}

/// Drops the entry `name` from the corpus with its files; `on` is told
/// each step. An unknown name is refused and nothing is touched.
pub fn remove(corpus: &mut Corpus, name: &str, mut on: impl FnMut(Removed)) -> Result<(), String> {
    let Some(at) = corpus
        .manifest
        .entries
        .iter()
        .position(|e| e.recording == name)
    else {
        let names: Vec<&str> = corpus
            .manifest
            .entries
            .iter()
            .map(|e| e.recording.as_str())
            .collect();
        return Err(format!(
            "`{}` is not in {}: nothing removed (it has {} entries{})",
            name,
            corpus.root.join(MANIFEST).display(),
            names.len(),
            if names.is_empty() {
                String::new()
            } else {
                format!(", e.g. {}", names[..names.len().min(3)].join(", "))
            }
        ));
    };
    // the manifest first: a failure after it leaves files the corpus no
    // longer names, never an entry whose files are gone
    corpus.manifest.entries.remove(at);
    let manifest = corpus.root.join(MANIFEST);
    corpus
        .save()
        .map_err(|e| format!("{}: {e}", manifest.display()))?;
    on(Removed::Entry(&manifest));
    let recording = corpus.stored_recording_path(name);
    let files: [PathBuf; 3] = [
        recording.clone(),
        recording.with_extension("origin.toml"),
        corpus
            .root
            .join("golden/snapshots")
            .join(format!("{name}.snap")),
    ];
    for f in &files {
        if removed(f, std::fs::remove_file(f))? {
            on(Removed::File(f));
        }
    }
    let goldens = corpus.root.join("golden").join(name);
    if removed(&goldens, std::fs::remove_dir_all(&goldens))? {
        on(Removed::Goldens(&goldens));
    }
    Ok(())
}
