//! `drivebench costs [--costs FILE]`: the C28x cost table with each entry's
//! source.

use std::path::PathBuf;

use crate::cpu::CostTable;

use super::{CmdResult, Outcome};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A cost table file to check and print instead of the shipped one.
    #[arg(long)]
    costs: Option<PathBuf>,
}

pub fn run(args: Args) -> CmdResult {
    let table = match &args.costs {
        Some(file) => CostTable::load(file)?,
        None => CostTable::shipped(),
    };
    let origin = args
        .costs
        .as_ref()
        .map(|f| f.display().to_string())
        .unwrap_or_else(|| "data/c28x_costs.toml (shipped)".into());
    println!("C28x cycle costs from {origin}; 100 MHz: 1 cycle = 10 ns\n");
    println!(
        "{:<18} {:>6}  {:<9}  source",
        "operation", "cycles", "basis"
    );
    for e in table.entries() {
        let mut lines = wrap(&e.source, 90).into_iter();
        println!(
            "{:<18} {:>6}  {:<9}  {}",
            e.op.key(),
            e.cycles,
            e.basis.name(),
            lines.next().unwrap_or_default()
        );
        for line in lines {
            println!("{:<38}{line}", "");
        }
    }
    Ok(Outcome::Success)
}

/// Greedy word wrap for the source column.
fn wrap(text: &str, width: usize) -> Vec<String> {
    let mut lines = vec![String::new()];
    for word in text.split_whitespace() {
        let line = lines.last_mut().expect("never empty");
        if !line.is_empty() && line.len() + 1 + word.len() > width {
            lines.push(word.to_string());
        } else {
            if !line.is_empty() {
                line.push(' ');
            }
            line.push_str(word);
        }
    }
    lines
}
