//! Structure-aware mutations of the text formats: TOML (calibrations,
//! scenarios, vehicles) through typed edits of the parsed table (numbers to
//! huge, negative, NaN or float-for-int, dropped keys, unknown keys,
//! resized arrays) and line edits (duplicated tables, dropped or repeated
//! lines), and the profile CSV through line and cell edits.

use rand::Rng;
use toml::{Table, Value};

use crate::mutate::{interesting, replace_number, FuzzRng, INTERESTING_TEXT};

/// Where a value sits in a table.
#[derive(Debug, Clone)]
enum Step {
    Key(String),
    Index(usize),
}

fn paths(v: &Value, at: &mut Vec<Step>, out: &mut Vec<Vec<Step>>) {
    out.push(at.clone());
    match v {
        Value::Table(t) => {
            for (k, x) in t {
                at.push(Step::Key(k.clone()));
                paths(x, at, out);
                at.pop();
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                at.push(Step::Index(i));
                paths(x, at, out);
                at.pop();
            }
        }
        _ => {}
    }
}

fn get_mut<'a>(mut v: &'a mut Value, path: &[Step]) -> Option<&'a mut Value> {
    for s in path {
        v = match (s, v) {
            (Step::Key(k), Value::Table(t)) => t.get_mut(k)?,
            (Step::Index(i), Value::Array(a)) => a.get_mut(*i)?,
            _ => return None,
        };
    }
    Some(v)
}

/// Strings the readers parse as names, formats, enums and paths (never
/// absolute paths: a scenario reads the files it names).
const WILD_STRINGS: [&str; 14] = [
    "",
    "I14Q18",
    "I0Q32",
    "I1Q31",
    "I32Q0",
    "Q18",
    "kf5",
    "kf9",
    "5ms",
    "dry",
    "icy",
    "speed",
    "profiles/speed_wave.csv",
    "../data/vehicles/thesis.toml",
];

fn wild_float(rng: &mut FuzzRng) -> f64 {
    [
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        1e308,
        -1e308,
        0.0,
        -0.0,
        5e-324,
        -1.0,
        1e-300,
        2147483648.0,
        0.5,
    ][rng.random_range(0..12)]
}

/// A replacement for `v` of a surprising value or type.
fn wild_value(v: &Value, rng: &mut FuzzRng) -> Value {
    let huge = interesting(rng) as i64;
    match (v, rng.random_range(0..4)) {
        (Value::Integer(_), 0) => Value::Float(wild_float(rng)),
        (Value::Integer(i), 1) => Value::Integer(i.wrapping_neg()),
        (Value::Integer(_), _) => Value::Integer(huge),
        (Value::Float(_), 0) => Value::Integer(huge),
        (Value::Float(f), 1) => Value::Float(-f * 1e10),
        (Value::Float(_), _) => Value::Float(wild_float(rng)),
        (Value::String(_), 0) => Value::Integer(huge),
        (Value::String(_), _) => {
            Value::String(WILD_STRINGS[rng.random_range(0..WILD_STRINGS.len())].into())
        }
        (Value::Boolean(b), 0) => Value::Boolean(!b),
        (Value::Array(a), 0) => Value::Array(a.iter().chain(a.iter()).cloned().collect()),
        (Value::Array(a), 1) => Value::Array(a.iter().take(a.len() / 2).cloned().collect()),
        (Value::Array(a), 2) => Value::Array(vec![Value::Array(a.clone())]),
        (_, 0) => Value::Table(Table::new()),
        (_, 1) => Value::Array(vec![]),
        _ => Value::Float(wild_float(rng)),
    }
}

/// One typed edit of parsed TOML; `None` when the text does not parse.
fn typed_edit(text: &str, rng: &mut FuzzRng) -> Option<String> {
    let mut root = Value::Table(text.parse::<Table>().ok()?);
    for _ in 0..rng.random_range(1..=3) {
        let mut all = Vec::new();
        paths(&root, &mut Vec::new(), &mut all);
        let path = all[rng.random_range(1..all.len().max(2)).min(all.len() - 1)].clone();
        match rng.random_range(0..10) {
            0 | 1 => {
                // drop the key (or array element)
                if let Some((last, parent)) = path.split_last() {
                    match (last, get_mut(&mut root, parent)?) {
                        (Step::Key(k), Value::Table(t)) => {
                            t.remove(k);
                        }
                        (Step::Index(i), Value::Array(a)) => {
                            a.remove(*i);
                        }
                        _ => {}
                    }
                }
            }
            2 => {
                if let Some(Value::Table(t)) =
                    get_mut(&mut root, &path[..path.len().saturating_sub(1)])
                {
                    t.insert("unknown_key".into(), Value::Integer(1));
                }
            }
            _ => {
                let v = get_mut(&mut root, &path)?;
                *v = wild_value(v, rng);
            }
        }
    }
    toml::to_string(&root).ok()
}

/// Line edits: drop, repeat or swap lines, or repeat a whole `[table]`
/// section (a duplicate table).
fn line_edit(text: &str, rng: &mut FuzzRng) -> String {
    let mut lines: Vec<&str> = text.lines().collect();
    if lines.is_empty() {
        return String::new();
    }
    let i = rng.random_range(0..lines.len());
    let j = rng.random_range(0..lines.len());
    match rng.random_range(0..4) {
        0 => {
            lines.remove(i);
        }
        1 => lines.insert(j, lines[i]),
        2 => lines.swap(i, j),
        _ => {
            let headers: Vec<usize> = (0..lines.len())
                .filter(|&k| lines[k].starts_with('['))
                .collect();
            if let Some(&h) = headers.get(rng.random_range(0..headers.len().max(1))) {
                let end = (h + 1..lines.len())
                    .find(|&k| lines[k].starts_with('['))
                    .unwrap_or(lines.len());
                let section: Vec<&str> = lines[h..end].to_vec();
                lines.extend(section);
            }
        }
    }
    let mut s = lines.join("\n");
    s.push('\n');
    s
}

/// A typed edit of one `key = value` line, on the text (no parse, so as
/// fast as a byte mutation): the value replaced by one of another type or
/// range (numbers to huge, negative, NaN, float-for-int; strings to
/// formats and names; arrays emptied or nested), the key renamed (an
/// unknown key) or the line dropped (a missing key).
fn value_edit(text: &str, rng: &mut FuzzRng) -> Option<String> {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let candidates: Vec<usize> = (0..lines.len())
        .filter(|&i| !lines[i].starts_with(['[', '#']) && lines[i].contains(" = "))
        .collect();
    if candidates.is_empty() {
        return None;
    }
    let i = candidates[rng.random_range(0..candidates.len())];
    let (key, value) = lines[i].split_once(" = ")?;
    let (key, value) = (key.to_string(), value.trim().to_string());
    let pick = |list: &[&str], rng: &mut FuzzRng| list[rng.random_range(0..list.len())].to_string();
    let new = match rng.random_range(0..8) {
        0 => return Some(without_line(&lines, i)),
        1 => {
            lines[i] = format!("{key}_x = {value}");
            return Some(lines.join("\n") + "\n");
        }
        _ if value.starts_with('"') => match rng.random_range(0..3) {
            0 => pick(&["0", "1.5", "[]", "true"], rng),
            _ => format!(
                "{:?}",
                WILD_STRINGS[rng.random_range(0..WILD_STRINGS.len())]
            ),
        },
        _ if value.starts_with('[') => match rng.random_range(0..4) {
            0 => pick(&["[]", "[[]]", "[[], []]", "\"[]\""], rng),
            1 => format!("[{value}]"),
            2 => format!(
                "{}, {}",
                value.trim_end_matches(']'),
                value.trim_start_matches('[')
            ),
            _ => {
                let mut b = value.into_bytes();
                replace_number(&mut b, rng);
                String::from_utf8(b).ok()?
            }
        },
        _ if value == "true" || value == "false" => pick(&["true", "false", "1", "\"yes\""], rng),
        _ if value.contains(['.', 'e', 'E']) || value.contains("nan") || value.contains("inf") => {
            pick(
                &[
                    "nan",
                    "inf",
                    "-inf",
                    "1e308",
                    "-1e308",
                    "-0.0",
                    "5e-324",
                    "3",
                    "-1",
                    "9223372036854775807",
                    "\"1.0\"",
                ],
                rng,
            )
        }
        _ => pick(
            &[
                "1.5",
                "-1",
                "0",
                "nan",
                "4294967296",
                "9223372036854775807",
                "-9223372036854775808",
                "65536",
                "\"1\"",
            ],
            rng,
        ),
    };
    lines[i] = format!("{key} = {new}");
    Some(lines.join("\n") + "\n")
}

fn without_line(lines: &[String], i: usize) -> String {
    let mut out = String::new();
    for (k, l) in lines.iter().enumerate() {
        if k != i {
            out.push_str(l);
            out.push('\n');
        }
    }
    out
}

/// One structure-aware mutation of TOML text: mostly [`value_edit`]s; a
/// typed edit of the parsed table (slower: a parse and a write) for one
/// case in ten.
pub fn mutate_toml(bytes: &[u8], rng: &mut FuzzRng) -> Option<Vec<u8>> {
    let text = std::str::from_utf8(bytes).ok()?;
    match rng.random_range(0..10) {
        0 => typed_edit(text, rng).map(String::into_bytes),
        1..=5 => value_edit(text, rng).map(String::into_bytes),
        6 | 7 => Some(line_edit(text, rng).into_bytes()),
        _ => {
            let mut b = bytes.to_vec();
            replace_number(&mut b, rng).then_some(b)
        }
    }
}

/// One structure-aware mutation of a profile CSV: a number replaced, a
/// line dropped, repeated or swapped, a cell added or emptied.
pub fn mutate_csv(bytes: &[u8], rng: &mut FuzzRng) -> Option<Vec<u8>> {
    let text = std::str::from_utf8(bytes).ok()?;
    match rng.random_range(0..4) {
        0 | 1 => {
            let mut b = bytes.to_vec();
            replace_number(&mut b, rng).then_some(b)
        }
        2 => Some(line_edit(text, rng).into_bytes()),
        _ => {
            let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
            if lines.is_empty() {
                return None;
            }
            let i = rng.random_range(0..lines.len());
            let t = INTERESTING_TEXT[rng.random_range(0..INTERESTING_TEXT.len())];
            lines[i] = match rng.random_range(0..3) {
                0 => format!("{},{t}", lines[i]),
                1 => format!("{t},{}", lines[i].split(',').nth(1).unwrap_or("")),
                _ => format!("{},", lines[i].split(',').next().unwrap_or("")),
            };
            Some((lines.join("\n") + "\n").into_bytes())
        }
    }
}
