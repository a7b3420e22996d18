//! `drivebench remove NAME`: undoes `drivebench add NAME`. Drops the
//! manifest entry and deletes what `add`, `bless` and the snapshot step
//! made for it: `recordings/NAME.mcap` and its `NAME.origin.toml` sidecar,
//! `golden/NAME/` and `golden/snapshots/NAME.snap`. A scenario file
//! `recordings/NAME.toml` (a synthesised recording's source) is kept. An
//! unknown name is refused and nothing is touched.

use crate::corpus::remove::{remove, Removed};
use crate::corpus::Corpus;

use super::{BadInput, CmdResult, Ctx, Outcome};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording's name in the corpus manifest.
    name: String,
}

pub fn run(args: Args, ctx: &Ctx) -> CmdResult {
    if !crate::corpus::add::valid_name(&args.name) {
        return Err(BadInput(format!(
            "`{}` is not a corpus name (letters, digits, _ and -): nothing removed",
            args.name
        )));
    }
    let mut corpus = Corpus::open(&ctx.root()?)?;
    remove(&mut corpus, &args.name, |r| match r {
        Removed::Entry(manifest) => ctx.note(format_args!(
            "removed the entry {} from {}",
            args.name,
            manifest.display()
        )),
        Removed::File(f) => ctx.note(format_args!("deleted {}", f.display())),
        Removed::Goldens(d) => ctx.note(format_args!("deleted {}/", d.display())),
    })
    .map_err(BadInput)?;
    println!("removed {}", args.name);
    Ok(Outcome::Success)
}
