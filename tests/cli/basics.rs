//! The real `drivebench` binary: `q`, `costs`, help and exit codes, and the
//! one command-line convention every subcommand follows (`src/cli/mod.rs`).

use crate::cli;
use cli::{run as drivebench, stderr, stdout, TempDir};

#[test]
fn q_shows_raw_hex_value_error_resolution_and_range() {
    let o = drivebench(&["q", "1.5", "--q", "18"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let s = stdout(&o);
    assert!(s.contains("393216 = 0x00060000"), "{s}");
    assert!(s.contains("I14Q18"), "{s}");
    assert!(s.contains("-8192 to 8191.99999"), "{s}");
    assert!(s.contains("3.814697265625e-6"), "{s}");

    // a value that is not exact shows its quantisation error
    let o = drivebench(&["q", "-0.1", "--q", "I14Q18"]);
    let s = stdout(&o);
    assert!(s.contains("-26214 = 0xFFFF999A"), "{s}");
    assert!(s.contains("+0.400 LSB"), "{s}");
}

#[test]
fn q_bad_input_exits_2_with_a_message() {
    for (args, needle) in [
        (&["q", "9000", "--q", "18"][..], "does not fit I14Q18"),
        (&["q", "1", "--q", "31"][..], "Q31"),
        (&["q", "1", "--q", "0"][..], "Q0"),
        (&["q", "abc", "--q", "18"][..], "`abc` is not a number"),
        (&["q", "nan", "--q", "18"][..], "not a finite number"),
    ] {
        let o = drivebench(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
        assert!(!stderr(&o).contains("panicked"), "{args:?}");
    }
}

#[test]
fn costs_lists_every_entry_with_its_source() {
    let o = drivebench(&["costs"]);
    assert_eq!(o.status.code(), Some(0));
    let s = stdout(&o);
    for op in drivebench::cpu::Op::ALL {
        assert!(
            s.lines().any(|l| l.starts_with(op.key())),
            "{} missing:\n{s}",
            op.key()
        );
    }
    assert!(s.contains("IQNdiv.asm"), "{s}");
}

#[test]
fn costs_rejects_a_bad_table_naming_the_entry() {
    let dir = TempDir::new("costs");
    let file = dir.join("costs.toml");
    let text = drivebench::cpu::cost::SHIPPED_COSTS_TOML.replace("cycles = 65", "cycles = -1");
    std::fs::write(&file, text).unwrap();
    let o = drivebench(&["costs", "--costs", file.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("iq_sqrt.cycles"), "{}", stderr(&o));
    let o = drivebench(&[
        "costs",
        "--costs",
        dir.join("absent.toml").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("absent.toml"), "{}", stderr(&o));
}

#[test]
fn help_lists_subcommands_and_usage_errors_exit_2() {
    let o = drivebench(&["--help"]);
    assert_eq!(o.status.code(), Some(0));
    assert!(
        stdout(&o).contains("costs") && stdout(&o).contains("q "),
        "{}",
        stdout(&o)
    );
    assert_eq!(drivebench(&["no-such-command"]).status.code(), Some(2));
    assert_eq!(drivebench(&[]).status.code(), Some(2));
}

/// The subcommands `drivebench --help` lists (without `help`).
fn subcommands() -> Vec<String> {
    let o = drivebench(&["--help"]);
    assert_eq!(o.status.code(), Some(0));
    let help = stdout(&o);
    let list: Vec<String> = help
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next())
        .filter(|name| *name != "help")
        .map(str::to_string)
        .collect();
    assert!(list.len() >= 10, "{help}");
    list
}

/// The option lines of a `--help`: each option's flags and value, e.g.
/// `-o, --output <FILE>`.
fn options(help: &str) -> Vec<String> {
    help.lines()
        .map(str::trim_start)
        .filter(|l| l.starts_with('-'))
        .map(|l| l.split("  ").next().unwrap_or(l).trim().to_string())
        .collect()
}

#[test]
fn every_subcommand_help_follows_the_one_convention() {
    let mut problems = Vec::new();
    for sub in subcommands() {
        let o = drivebench(&[&sub, "--help"]);
        assert_eq!(o.status.code(), Some(0), "{sub} --help");
        let opts = options(&stdout(&o));
        let has = |flag: &str| opts.iter().any(|o| o == flag);
        if !has("-q, --quiet") {
            problems.push(format!("{sub}: no `-q, --quiet` switch"));
        }
        if !has("--root <DIR>") {
            problems.push(format!("{sub}: no `--root <DIR>`"));
        }
        for o in &opts {
            // --json is a switch: JSON on stdout, never a file name
            if o.starts_with("--json") && o != "--json" {
                problems.push(format!("{sub}: `{o}`: --json takes no value"));
            }
            // -q is --quiet only (the Q format of `q` is `--q N`)
            if o.starts_with("-q") && o != "-q, --quiet" {
                problems.push(format!("{sub}: `{o}`: -q is --quiet"));
            }
            // files are written with -o/--output FILE
            if o.contains("--output") && o != "-o, --output <FILE>" {
                problems.push(format!("{sub}: `{o}`: write files with -o, --output"));
            }
        }
        // one default pipeline everywhere
        let help = stdout(&o);
        if help.contains("--pipeline <") {
            // the option's text, down to the next option (its possible
            // values are listed with their help in between)
            let mut lines = help.lines().skip_while(|l| !l.contains("--pipeline <"));
            let first = lines.next().unwrap_or_default();
            let line = std::iter::once(first)
                .chain(lines.take_while(|l| {
                    let t = l.trim_start();
                    !(t.starts_with("--") || t.get(2..4) == Some(", "))
                }))
                .collect::<Vec<_>>()
                .join(" ");
            if !line.contains("[default: kf5-rls]") {
                problems.push(format!(
                    "{sub}: --pipeline does not default to kf5-rls: {line}"
                ));
            }
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn q_takes_its_format_as_long_q_only() {
    let o = drivebench(&["q", "1.5", "-q", "18"]);
    assert_eq!(o.status.code(), Some(2), "{}", stdout(&o));
    let o = drivebench(&["q", "1.5", "--q", "18", "-q"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stdout(&o).contains("393216"), "{}", stdout(&o));
}
