//! The docs quote figures from files that commands write, never from memory. A quoted figure is
//! marked in the Markdown by an HTML comment right after the number, naming the file (relative
//! to the repository's root) and the JSON path of the value it quotes, optionally times a scale:
//!
//! ```text
//! the pre-cut state at 28.97<!-- docs/mcap/mockup-vine-summary-plain.json#precut_time_s --> s
//! 0.42<!-- docs/mcap/mockup-vine-summary-plain.json#final_position_error_m*1000 --> mm
//! 99.2<!-- docs/campaign/report.json#nominal.true_success_rate*100 --> %
//! ```
//!
//! A path is a chain of object keys and array indices joined by `.`. The comment is invisible
//! when the page is rendered. This test reads README.md and every `.md` under docs/, finds each
//! marker and checks the number before it.
//!
//! The rounding rule: the number as written (thousands separators `,` removed) must equal the
//! file's value times the scale, rounded to the decimals the text shows, i.e. differ from it by
//! at most half a unit of the last digit shown (`1,727` quotes a value in [1726.5, 1727.5],
//! `0.42` one in [0.415, 0.425]). A marker whose file is missing or not JSON, whose path does
//! not exist or does not hold a number, or that has no number right before it fails the test.

use std::path::{Path, PathBuf};

/// The fewest markers the docs must hold: a guard against the markers being lost (a page
/// rewritten without them) while this test still passes on an empty set. The docs hold more.
const MIN_MARKERS: usize = 60;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn markdown_files() -> Vec<PathBuf> {
    let mut out = vec![root().join("README.md")];
    let mut stack = vec![root().join("docs")];
    while let Some(dir) = stack.pop() {
        let rd = std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "md") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// One marker: where it is, the number as written, the file, the JSON path, the scale.
#[derive(Debug)]
struct Marker {
    line: usize,
    text: String,
    file: String,
    path: String,
    scale: f64,
}

/// Is this HTML comment's inner text a marker (`FILE#PATH[*SCALE]`, no space)? Any comment of
/// that shape is taken as one, so a misspelt file name is an error, not a silent skip.
fn is_marker(inner: &str) -> bool {
    !inner.is_empty() && !inner.contains(char::is_whitespace) && inner.contains('#')
}

/// Every marker of a page, or the first malformed one (named by its line).
fn markers(page: &str) -> Result<Vec<Marker>, String> {
    let mut out = Vec::new();
    for (i, line) in page.lines().enumerate() {
        let mut from = 0;
        while let Some(at) = line[from..].find("<!--") {
            let start = from + at;
            let Some(len) = line[start..].find("-->") else {
                break;
            };
            let end = start + len + 3;
            let inner = line[start + 4..start + len].trim();
            from = end;
            if !is_marker(inner) {
                continue;
            }
            let (file, path_scale) = inner.split_once('#').unwrap_or((inner, ""));
            if !file.ends_with(".json") {
                return Err(format!(
                    "line {}: marker {inner:?} names {file:?}, not a .json file",
                    i + 1
                ));
            }
            let (path, scale) = match path_scale.split_once('*') {
                Some((p, s)) => (
                    p,
                    s.parse::<f64>()
                        .map_err(|_| format!("line {}: bad scale {s:?} in {inner:?}", i + 1))?,
                ),
                None => (path_scale, 1.0),
            };
            if path.is_empty() {
                return Err(format!("line {}: marker {inner:?} has no JSON path", i + 1));
            }
            let before = &line[..start];
            let tail: Vec<char> = before
                .chars()
                .rev()
                .take_while(|c| c.is_ascii_digit() || *c == '.' || *c == ',' || *c == '-')
                .collect();
            let num: String = tail.into_iter().rev().collect();
            let num = num.trim_start_matches([',', '.']).to_string();
            if !num.chars().any(|c| c.is_ascii_digit()) {
                return Err(format!(
                    "line {}: marker {inner:?} has no number right before it",
                    i + 1
                ));
            }
            out.push(Marker {
                line: i + 1,
                text: num,
                file: file.to_string(),
                path: path.to_string(),
                scale,
            });
        }
    }
    Ok(out)
}

/// The value at a `.`-joined path of object keys and array indices.
fn lookup<'a>(v: &'a serde_json::Value, path: &str) -> Option<&'a serde_json::Value> {
    let mut cur = v;
    for key in path.split('.') {
        cur = match cur {
            serde_json::Value::Array(a) => a.get(key.parse::<usize>().ok()?)?,
            serde_json::Value::Object(o) => o.get(key)?,
            _ => return None,
        };
    }
    Some(cur)
}

/// Does the written number equal `value` rounded to the decimals it shows?
fn matches(text: &str, value: f64) -> bool {
    let plain = text.replace(',', "");
    let Ok(shown) = plain.parse::<f64>() else {
        return false;
    };
    let decimals = plain.split_once('.').map_or(0, |(_, d)| d.len()) as i32;
    let half_unit = 0.5 * 10f64.powi(-decimals);
    (value - shown).abs() <= half_unit * (1.0 + 1e-9)
}

/// Checks every marker of `page` (named `name` in messages) against the files under `base`;
/// returns the number of figures checked and the errors.
fn check_page(base: &Path, name: &str, page: &str) -> (usize, Vec<String>) {
    let list = match markers(page) {
        Ok(l) => l,
        Err(e) => return (0, vec![format!("{name}: {e}")]),
    };
    let mut checked = 0;
    let mut errors = Vec::new();
    for m in list {
        let json: serde_json::Value = match std::fs::read(base.join(&m.file))
            .map_err(|e| e.to_string())
            .and_then(|b| serde_json::from_slice(&b).map_err(|e| e.to_string()))
        {
            Ok(j) => j,
            Err(e) => {
                errors.push(format!("{name}:{}: {}: {e}", m.line, m.file));
                continue;
            }
        };
        match lookup(&json, &m.path).and_then(|v| v.as_f64()) {
            None => errors.push(format!(
                "{name}:{}: {} has no number at {:?}",
                m.line, m.file, m.path
            )),
            Some(v) if !matches(&m.text, v * m.scale) => errors.push(format!(
                "{name}:{}: the text says {} but {}#{} is {}{}",
                m.line,
                m.text,
                m.file,
                m.path,
                v,
                if m.scale == 1.0 {
                    String::new()
                } else {
                    format!(" (× {} = {})", m.scale, v * m.scale)
                }
            )),
            Some(_) => checked += 1,
        }
    }
    (checked, errors)
}

#[test]
fn every_quoted_figure_equals_its_file() {
    let base = root();
    let mut checked = 0;
    let mut errors = Vec::new();
    for md in markdown_files() {
        let page = std::fs::read_to_string(&md).unwrap_or_else(|e| panic!("{}: {e}", md.display()));
        let name = md.strip_prefix(&base).unwrap_or(&md).display().to_string();
        let (n, e) = check_page(&base, &name, &page);
        checked += n;
        errors.extend(e);
    }
    assert!(errors.is_empty(), "{}", errors.join("\n"));
    assert!(
        checked >= MIN_MARKERS,
        "only {checked} marked figures found in README.md and docs/ (at least {MIN_MARKERS} expected)"
    );
}

#[test]
fn the_marker_check_catches_wrong_figures_and_bad_markers() {
    let page = "a 28.97<!-- x.json#a.b --> s, 1,234<!-- y.json#c.0*1000 --> and <!-- a note -->";
    let m = markers(page).unwrap();
    assert_eq!(m.len(), 2);
    assert_eq!((m[0].text.as_str(), m[0].path.as_str()), ("28.97", "a.b"));
    assert_eq!((m[1].text.as_str(), m[1].scale), ("1,234", 1000.0));
    assert!(matches("28.97", 28.974));
    assert!(!matches("28.97", 28.976));
    assert!(matches("1,234", 1234.4));
    assert!(!matches("1,234", 1235.0));
    assert!(matches("0", 0.0));
    assert!(!matches("0", 1.0));
    assert!(markers("no number <!-- x.json#a -->").is_err());
    assert!(markers("7<!-- x.jsn#a -->").is_err());
    assert!(markers("7<!-- x.json# -->").is_err());
    assert!(markers("7<!-- x.json#a*k -->").is_err());
    let v = serde_json::json!({"a": [1.5, {"b": 2}]});
    assert_eq!(lookup(&v, "a.1.b").and_then(|x| x.as_f64()), Some(2.0));
    assert!(lookup(&v, "a.2").is_none());
    assert!(lookup(&v, "c").is_none());

    // End to end on a scratch folder: a right figure passes, a wrong one, a missing path and a
    // missing file each fail with their own message.
    let dir = std::env::temp_dir().join(format!("precut-docs-figures-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("f.json"), r#"{"t": 28.97, "n": [1727]}"#).unwrap();
    let (n, e) = check_page(
        &dir,
        "p",
        "28.97<!-- f.json#t --> and 1,727<!-- f.json#n.0 -->",
    );
    assert_eq!((n, e.len()), (2, 0), "{e:?}");
    let (_, e) = check_page(&dir, "p", "29.1<!-- f.json#t -->");
    assert!(e.len() == 1 && e[0].contains("the text says 29.1"), "{e:?}");
    let (_, e) = check_page(&dir, "p", "1<!-- f.json#missing -->");
    assert!(e.len() == 1 && e[0].contains("has no number at"), "{e:?}");
    let (_, e) = check_page(&dir, "p", "1<!-- nothere.json#t -->");
    assert!(e.len() == 1 && e[0].contains("nothere.json"), "{e:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}
