//! `drivebench remove NAME`: undoes `drivebench add NAME`. Drops the
//! manifest entry and deletes what `add`, `bless` and the snapshot step
//! made for it: `recordings/NAME.mcap` and its `NAME.origin.toml` sidecar,
//! `golden/NAME/` and `golden/snapshots/NAME.snap`. A scenario file
//! `recordings/NAME.toml` (a synthesised recording's source) is kept. An
//! unknown name is refused and nothing is touched.

use std::path::{Path, PathBuf};

use crate::corpus::{Corpus, MANIFEST};

use super::{BadInput, CmdResult, Ctx, Outcome};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording's name in the corpus manifest.
    name: String,
}

fn removed(path: &Path, result: std::io::Result<()>) -> Result<bool, BadInput> {
    match result {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(false),
        Err(e) => Err(BadInput(format!("{}: cannot remove: {e}", path.display()))),
    }
}

pub fn run(args: Args, ctx: &Ctx) -> CmdResult {
    if !crate::corpus::add::valid_name(&args.name) {
        return Err(BadInput(format!(
            "`{}` is not a corpus name (letters, digits, _ and -): nothing removed",
            args.name
        )));
    }
    let mut corpus = Corpus::open(&ctx.root()?)?;
    let Some(at) = corpus
        .manifest
        .entries
        .iter()
        .position(|e| e.recording == args.name)
    else {
        let names: Vec<&str> = corpus
            .manifest
            .entries
            .iter()
            .map(|e| e.recording.as_str())
            .collect();
        return Err(BadInput(format!(
            "`{}` is not in {}: nothing removed (it has {} entries{})",
            args.name,
            corpus.root.join(MANIFEST).display(),
            names.len(),
            if names.is_empty() {
                String::new()
            } else {
                format!(", e.g. {}", names[..names.len().min(3)].join(", "))
            }
        )));
    };
    // the manifest first: a failure after it leaves files the corpus no
    // longer names, never an entry whose files are gone
    corpus.manifest.entries.remove(at);
    let manifest = corpus.root.join(MANIFEST);
    corpus
        .save()
        .map_err(|e| BadInput(format!("{}: {e}", manifest.display())))?;
    ctx.note(format_args!(
        "removed the entry {} from {}",
        args.name,
        manifest.display()
    ));
    let recording = corpus.stored_recording_path(&args.name);
    let files: [PathBuf; 3] = [
        recording.clone(),
        recording.with_extension("origin.toml"),
        corpus
            .root
            .join("golden/snapshots")
            .join(format!("{}.snap", args.name)),
    ];
    for f in &files {
        if removed(f, std::fs::remove_file(f))? {
            ctx.note(format_args!("deleted {}", f.display()));
        }
    }
    let goldens = corpus.root.join("golden").join(&args.name);
    if removed(&goldens, std::fs::remove_dir_all(&goldens))? {
        ctx.note(format_args!("deleted {}/", goldens.display()));
    }
    println!("removed {}", args.name);
    Ok(Outcome::Success)
}
