//! The real `drivebench` binary: `q`, `costs`, help and exit codes.

use std::process::{Command, Output};

fn drivebench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_drivebench"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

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
    let dir = std::env::temp_dir().join(format!("drivebench-costs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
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
    std::fs::remove_dir_all(&dir).unwrap();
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
