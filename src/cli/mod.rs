//! The `drivebench` command line: one file per subcommand, each thin (parse,
//! call the library, print). Exit codes, for every subcommand: 0 success,
//! 1 a check failed (drift, budget), 2 bad input or usage.
//!
//! One convention for every subcommand (`tests/cli/basics.rs` checks each
//! `--help` against it):
//! - stdout is the result; `--json` is always a switch that prints the
//!   result as JSON on stdout, the human text then going to stderr;
//! - files are written with `-o/--output FILE` (and `check --junit FILE`),
//!   atomically, each announced on stderr as `wrote FILE`;
//! - `-q/--quiet` (no progress, notes or `wrote` lines) and `--root DIR`
//!   are global; without `--root` the root is the nearest directory
//!   upwards holding `golden/manifest.toml`, and default calibration and
//!   data paths are resolved against it.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// `println!` to a [`Human`] sink: `say!(h, "...", args)`.
macro_rules! say {
    ($h:expr) => {
        $h.line("")
    };
    ($h:expr, $($arg:tt)*) => {
        $h.line(format_args!($($arg)*))
    };
}

mod add;
mod bless;
mod check;
mod costs;
mod costs_fit;
pub mod design;
mod import;
mod profile;
mod q;
mod remove;
mod replay;
mod synth;

/// How a subcommand ended, when it ran to completion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Everything passed: exit 0.
    Success,
    /// A check ran and failed (drift, budget): exit 1.
    CheckFailed,
}

/// Bad input or usage: printed on stderr, exit 2. Every library error
/// converts into one, keeping its message (which names file, key, channel or
/// time) and its causes.
#[derive(Debug)]
pub struct BadInput(pub String);

pub use crate::report::error_chain;

impl<E: std::error::Error> From<E> for BadInput {
    fn from(e: E) -> Self {
        BadInput(error_chain(&e))
    }
}

/// What a subcommand returns.
pub type CmdResult = Result<Outcome, BadInput>;

/// Deterministic replay and regression bench for fixed-point EV speed and
/// mass estimators (TMS320C28x IQmath emulation, modelled cycle costs).
#[derive(Debug, Parser)]
#[command(name = "drivebench", version, about, long_about = None)]
pub struct Cli {
    #[command(flatten)]
    global: Global,
    #[command(subcommand)]
    command: Command,
}

/// The options every subcommand takes.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct Global {
    /// Print only the result and errors: no progress, notes or `wrote FILE` lines.
    #[arg(short, long, global = true)]
    pub quiet: bool,
    /// The repository root (holds golden/manifest.toml, calibrations/,
    /// recordings/). Default: the nearest directory upwards holding
    /// golden/manifest.toml.
    #[arg(long, global = true, value_name = "DIR")]
    pub root: Option<PathBuf>,
}

/// What every subcommand is run with: the global options, and where its
/// human text and notes go.
#[derive(Debug, Clone, Default)]
pub struct Ctx {
    pub global: Global,
}

/// The directory holding `golden/manifest.toml` nearest `from` upwards.
fn find_root(from: &Path) -> Option<PathBuf> {
    let from = std::path::absolute(from).ok()?;
    from.ancestors()
        .find(|d| d.join(crate::corpus::MANIFEST).is_file())
        .map(Path::to_path_buf)
}

impl Ctx {
    /// The repository root: `--root`, else the nearest directory upwards
    /// of the working directory holding `golden/manifest.toml`.
    pub fn root(&self) -> Result<PathBuf, BadInput> {
        self.root_near(None)
    }

    /// [`Ctx::root`], also looking upwards of `input` (a recording given on
    /// the command line), so `drivebench replay ~/bench/recordings/x.mcap`
    /// works from any directory.
    pub fn root_near(&self, input: Option<&Path>) -> Result<PathBuf, BadInput> {
        if let Some(root) = &self.global.root {
            return Ok(root.clone());
        }
        let cwd = std::env::current_dir().unwrap_or_else(|_| PathBuf::from("."));
        find_root(&cwd)
            .or_else(|| input.and_then(|i| find_root(i.parent().unwrap_or(Path::new(".")))))
            .ok_or_else(|| {
                BadInput(format!(
                    "no {} in {} or any directory above it: run from the repository or give --root DIR",
                    crate::corpus::MANIFEST,
                    cwd.display()
                ))
            })
    }

    /// A note on stderr (not with `--quiet`).
    pub fn note(&self, text: impl std::fmt::Display) {
        if !self.global.quiet {
            eprintln!("{text}");
        }
    }

    /// Announces a written file on stderr: `wrote FILE`.
    pub fn wrote(&self, file: &Path) {
        self.note(format_args!("wrote {}", file.display()));
    }

    /// Writes `bytes` to `file` atomically and announces it.
    pub fn write(&self, file: &Path, bytes: &[u8]) -> Result<(), BadInput> {
        crate::util::atomic_file::write_atomic(file, bytes)
            .map_err(|e| BadInput(format!("{}: {e}", file.display())))?;
        self.wrote(file);
        Ok(())
    }

    /// Where the human text goes: stdout, or stderr when `--json` puts the
    /// JSON on stdout (then nothing with `--quiet`).
    pub fn human(&self, json: bool) -> Human {
        Human {
            to_stderr: json,
            quiet: self.global.quiet,
        }
    }
}

/// A sink for a subcommand's human-readable text ([`Ctx::human`]).
#[derive(Debug, Clone, Copy)]
pub struct Human {
    to_stderr: bool,
    quiet: bool,
}

impl Human {
    /// The text formatted whole first, then written at once: stderr is
    /// unbuffered and stdout flushes at each line, so a summary written
    /// piece by piece was a system call for each piece (6,800 of them for
    /// a 600 s drive's, 1.3 % of its replay's CPU).
    pub fn print(&self, text: impl std::fmt::Display) {
        use std::io::Write;
        if self.to_stderr && self.quiet {
            return;
        }
        let text = text.to_string();
        // a closed pipe ends the process (SIGPIPE's default action, set in
        // `main`); any other failure to write is not the command's error
        // and is not a panic
        let _ = if self.to_stderr {
            std::io::stderr().lock().write_all(text.as_bytes())
        } else {
            std::io::stdout().lock().write_all(text.as_bytes())
        };
    }

    pub fn line(&self, text: impl std::fmt::Display) {
        self.print(format_args!("{text}\n"));
    }
}

/// Prints JSON on stdout.
pub fn print_json(value: &impl serde::Serialize) -> Result<(), BadInput> {
    use std::io::Write;
    // written as it is serialised, not built whole first (a long drive's
    // summary has a checkpoint a second)
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    serde_json::to_writer_pretty(&mut out, value).map_err(|e| BadInput(e.to_string()))?;
    writeln!(out)
        .and_then(|()| out.flush())
        .map_err(|e| BadInput(format!("stdout: {e}")))
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Show a value in an IQ format: raw integer, represented value, error.
    Q(q::Args),
    /// Print the C28x cycle cost table with each entry's source.
    Costs(costs::Args),
    /// Offline design: models, discretisation, Kalman gain, mass Jacobians, calibration.
    Design(design::Args),
    /// Synthesise MCAP recordings from scenario files (closed-loop plant).
    Synth(synth::Args),
    /// Replay a recording through a firmware pipeline and summarise it.
    Replay(replay::Args),
    /// Replay the corpus and gate every state of every tick against golden.
    Check(check::Args),
    /// Regenerate golden traces after review (writes only with --accept).
    Bless(bless::Args),
    /// Make a recording a golden test of the corpus.
    Add(add::Args),
    /// Undo `add`: drop a recording from the corpus with its goldens.
    Remove(remove::Args),
    /// Import a vehicle log (CSV, or candump with a DBC) as a recording.
    Import(import::Args),
    /// Modelled C28x cycles per block, task and frame against the budget.
    Profile(profile::Args),
}

/// Parses the arguments, runs the subcommand, maps the result to an exit
/// code. Never panics on user input.
pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            // --help and --version are successes; everything else is usage.
            let _ = e.print();
            return if e.use_stderr() {
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    let ctx = Ctx { global: cli.global };
    let result = match cli.command {
        Command::Q(args) => q::run(args),
        Command::Costs(args) => costs::run(args, &ctx),
        Command::Design(args) => design::run(args, &ctx),
        Command::Synth(args) => synth::run(args, &ctx),
        Command::Replay(args) => replay::run(args, &ctx),
        Command::Check(args) => check::run(args, &ctx),
        Command::Bless(args) => bless::run(args, &ctx),
        Command::Add(args) => add::run(args, &ctx),
        Command::Remove(args) => remove::run(args, &ctx),
        Command::Import(args) => import::run(args, &ctx),
        Command::Profile(args) => profile::run(args, &ctx),
    };
    match result {
        Ok(Outcome::Success) => ExitCode::SUCCESS,
        Ok(Outcome::CheckFailed) => ExitCode::from(1),
        Err(BadInput(msg)) => {
            eprintln!("drivebench: error: {msg}");
            ExitCode::from(2)
        }
    }
}
