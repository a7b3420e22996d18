//! `drivebench import LOG --mapping MAP.toml [--dbc FILE.dbc] -o OUT.mcap`:
//! a vehicle log (CSV, or `candump -l` with a DBC) into a drivebench
//! recording, under the policies of `docs/import.md`. The recording is
//! checked by the strict reader before it is written, atomically; the
//! report of what was done goes to stdout (`--json`: JSON on stdout, the
//! text on stderr).

use std::path::PathBuf;

use crate::import::files::import_to;

use super::{BadInput, CmdResult, Ctx, Outcome};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The vehicle log: CSV, or a `candump -l` text log.
    log: PathBuf,
    /// The mapping file (columns or signals, units, policies; docs/import.md).
    #[arg(long, value_name = "FILE")]
    mapping: PathBuf,
    /// The DBC file that decodes a candump log.
    #[arg(long, value_name = "FILE")]
    dbc: Option<PathBuf>,
    /// The recording to write (MCAP).
    #[arg(short, long, value_name = "FILE")]
    output: PathBuf,
    /// The report as JSON on stdout (the text goes to stderr).
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args, ctx: &Ctx) -> CmdResult {
    let report = import_to(
        &args.log,
        &args.mapping,
        args.dbc.as_deref(),
        &args.output,
        &args.output,
    )
    .map_err(BadInput)?;
    if args.json {
        super::print_json(&report)?;
    }
    ctx.human(args.json).print(&report);
    ctx.wrote(&args.output);
    Ok(Outcome::Success)
}
