//! `drivebench add RECORDING.mcap`: makes a recording a golden test. Validates
//! it through the recording reader, copies it into `recordings/` with a
//! sidecar describing its origin, adds it to the manifest, replays it and
//! shows the summaries; writes its golden traces only with `--accept`.

use std::path::{Path, PathBuf};

use crate::corpus::add::{register, valid_name, Addition, Origin, Stored};
use crate::corpus::Corpus;
use crate::firmware::pipeline::PipelineKind;
use crate::session;

use super::{BadInput, CmdResult, Ctx, Outcome};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording to add (MCAP in the drivebench recording format), or a
    /// vehicle log with --mapping (imported as `drivebench import` does).
    recording: PathBuf,
    /// The log's mapping file: import the log first (docs/import.md).
    #[arg(long, value_name = "FILE")]
    mapping: Option<PathBuf>,
    /// The DBC file of a candump log (with --mapping).
    #[arg(long, value_name = "FILE", requires = "mapping")]
    dbc: Option<PathBuf>,
    /// Its name in the corpus (default: the file name without .mcap).
    #[arg(long)]
    name: Option<String>,
    /// Pipelines that gate it, comma-separated.
    #[arg(long, default_value = "kf5,kf5-rls,kf4,kf6", value_delimiter = ',')]
    pipelines: Vec<String>,
    /// Write its golden traces after showing the summaries.
    #[arg(long)]
    accept: bool,
}

pub fn run(args: Args, ctx: &Ctx) -> CmdResult {
    let Some(mapping) = args.mapping.clone() else {
        return add(args, None, ctx);
    };
    // a log: imported (streamed, checked by the reader) into a private
    // temporary file, then added from it; the file is removed whatever
    // happens
    let name = args
        .name
        .clone()
        .unwrap_or_else(|| session::recording_name(&args.recording));
    let label = PathBuf::from(format!("{name}.mcap"));
    let tmp = std::env::temp_dir().join(format!("drivebench-add-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&tmp).map_err(|e| BadInput(format!("{}: {e}", tmp.display())))?;
    let file = tmp.join(&label);
    let result = crate::import::files::import_to(
        &args.recording,
        &mapping,
        args.dbc.as_deref(),
        &file,
        &label,
    )
    .map_err(BadInput)
    .and_then(|report| {
        ctx.note(format_args!(
            "imported {}:\n{report}",
            args.recording.display()
        ));
        let source = args.recording.clone();
        add(
            Args {
                recording: file.clone(),
                name: Some(name),
                ..args
            },
            Some(source),
            ctx,
        )
    });
    let _ = std::fs::remove_dir_all(&tmp);
    result
}

/// Adds an MCAP recording; `source` is the log it was imported from.
fn add(args: Args, source: Option<PathBuf>, ctx: &Ctx) -> CmdResult {
    let pipelines: Vec<PipelineKind> = args
        .pipelines
        .iter()
        .map(|p| PipelineKind::parse(p.trim()))
        .collect::<Result<_, _>>()
        .map_err(BadInput)?;
    let name = args
        .name
        .clone()
        .unwrap_or_else(|| session::recording_name(&args.recording));
    if !valid_name(&name) {
        return Err(BadInput(format!(
            "`{name}` is not a corpus name: use letters, digits, _ and -"
        )));
    }
    let mut corpus = Corpus::open(&ctx.root()?)?;
    if corpus.manifest.entries.iter().any(|e| e.recording == name) {
        return Err(BadInput(format!(
            "`{name}` is already in the corpus; choose another --name"
        )));
    }
    // validated and replayed before anything is written
    let added = Addition::replay(&args.recording, &corpus, &pipelines, &name, args.accept)
        .map_err(BadInput)?;
    let target = match added
        .store(&corpus, &args.recording, &name)
        .map_err(BadInput)?
    {
        Stored::Already(target) => {
            ctx.note(format_args!(
                "{} is already in recordings/",
                target.display()
            ));
            target
        }
        Stored::Wrote(target) => {
            ctx.wrote(&target);
            target
        }
    };
    let origin = Origin::of(
        &added.metadata,
        source.as_ref().unwrap_or(&args.recording),
        source.is_some(),
        &corpus.root,
        added.bytes,
        added.hash.clone(),
    );
    register(
        &mut corpus,
        &target,
        &name,
        &pipelines,
        &origin,
        |f: &Path| ctx.wrote(f),
    )
    .map_err(BadInput)?;
    ctx.note(format_args!(
        "added {name} to the corpus (undo: drivebench remove {name})\n"
    ));
    for summary in &added.summaries {
        println!("{summary}");
    }
    if args.accept {
        added
            .write_goldens(&corpus, &name, &pipelines, |f| ctx.wrote(f))
            .map_err(BadInput)?;
        ctx.note(format_args!("record its summary snapshot with `INSTA_UPDATE=always cargo test --test corpus {name}` (or `cargo insta test --review`); the corpus test runs every manifest entry"));
    } else {
        ctx.note(format_args!("review the summaries above, then write the golden traces with `drivebench bless {name} --accept`"));
    }
    Ok(Outcome::Success)
}
