//! `precut record` and `precut verify` as a user runs them: a golden trace verifies (exit 0);
//! a trace with one output bit or one input bit flipped fails at that cycle with the field
//! named (exit 1); a cut or unknown-version file is a named error (exit 2).

mod common;

use std::fs::File;
use std::path::{Path, PathBuf};

use common::{precut, repo};
use precut_core::controller::Command;
use precut_host::golden::fields::{self, Flat, Value};
use precut_host::golden::format::{Compression, Record, TraceReader, TraceWriter};

const GOLDEN: &str = "fixtures/golden/mockup-vine.trace";

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("precut-golden-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Copies `src` to `dst` with `edit` applied to record `index` (0-based, step and ingest).
fn altered(src: &Path, dst: &Path, index: usize, edit: impl FnOnce(&mut Record)) {
    let mut r = TraceReader::new(File::open(src).unwrap()).unwrap();
    let mut h = r.header().clone();
    h.compression = Compression::Zlib(1);
    let mut w = TraceWriter::new(File::create(dst).unwrap(), &h).unwrap();
    let mut edit = Some(edit);
    let mut i = 0;
    while let Some(mut rec) = r.next_record().unwrap() {
        if matches!(rec, Record::End { .. }) {
            break;
        }
        if i == index {
            (edit.take().unwrap())(&mut rec);
        }
        w.record(&rec).unwrap();
        i += 1;
    }
    w.finish().unwrap();
}

/// Index of the record of step `cycle` in the golden trace, and the count of frames before it.
fn step_record(cycle: u64) -> usize {
    let mut r = TraceReader::new(File::open(repo().join(GOLDEN)).unwrap()).unwrap();
    let (mut i, mut steps) = (0, 0);
    while let Some(rec) = r.next_record().unwrap() {
        if let Record::Step { .. } = rec {
            if steps == cycle {
                return i;
            }
            steps += 1;
        }
        i += 1;
    }
    panic!("no step {cycle}");
}

fn json(s: &str) -> serde_json::Value {
    serde_json::from_str(s).unwrap_or_else(|e| panic!("{e}: {s}"))
}

#[test]
fn the_golden_trace_verifies() {
    let r = precut(&["verify", GOLDEN]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let v = json(&r.stdout);
    assert_eq!(v["ok"], true);
    assert_eq!(v["scene"], "mockup-vine");
    assert_eq!(v["frames"], 29);
    assert_eq!(v["cycles"], 501);
}

#[test]
fn one_flipped_output_bit_is_caught_at_its_cycle_and_field() {
    let cycle = 300;
    let index = step_record(cycle);
    let mut named = Flat::named();
    fields::command(&mut named, &Command::default());
    let k = (0..named.values.len())
        .find(|&i| named.name(i) == Some("telemetry.distance"))
        .unwrap();
    let dst = temp("output-bit.trace");
    altered(&repo().join(GOLDEN), &dst, index, |rec| {
        let Record::Step { outputs, .. } = rec else {
            panic!("not a step")
        };
        let Value::F64(b) = &mut outputs[k] else {
            panic!("not an f64")
        };
        *b ^= 1;
    });
    let r = precut(&["verify", dst.to_str().unwrap()]);
    assert_eq!(r.code, Some(1), "{}\n{}", r.stdout, r.stderr);
    let v = json(&r.stdout);
    assert_eq!(v["ok"], false);
    let m = &v["mismatch"];
    assert_eq!(m["call"], "step");
    assert_eq!(m["cycle"], cycle);
    assert_eq!(m["t"], 0.6);
    assert_eq!(m["field"], "telemetry.distance");
    assert_ne!(m["recorded"], m["replayed"]);
    assert!(
        r.stderr.contains("cycle 300") && r.stderr.contains("telemetry.distance"),
        "{}",
        r.stderr
    );
    std::fs::remove_file(dst).unwrap();
}

#[test]
fn one_flipped_input_bit_is_caught_at_its_cycle() {
    let cycle = 250;
    let index = step_record(cycle);
    let dst = temp("input-bit.trace");
    altered(&repo().join(GOLDEN), &dst, index, |rec| {
        let Record::Step { meas, .. } = rec else {
            panic!("not a step")
        };
        // q_c[1], a mantissa bit worth ~1e-4 rad: the commands of this very cycle change.
        meas.q_c[1] = f64::from_bits(meas.q_c[1].to_bits() ^ (1 << 40));
    });
    let r = precut(&["verify", dst.to_str().unwrap()]);
    assert_eq!(r.code, Some(1), "{}\n{}", r.stdout, r.stderr);
    let m = &json(&r.stdout)["mismatch"];
    assert_eq!(m["call"], "step");
    assert_eq!(m["cycle"], cycle);
    assert_eq!(m["field"], "qd_c[1]");
    assert_ne!(m["recorded"], m["replayed"]);
    std::fs::remove_file(dst).unwrap();
}

#[test]
fn cut_and_unknown_version_files_are_named_errors() {
    let good = std::fs::read(repo().join(GOLDEN)).unwrap();
    let cut = temp("cut.trace");
    std::fs::write(&cut, &good[..good.len() / 2]).unwrap();
    let r = precut(&["verify", cut.to_str().unwrap()]);
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    assert!(
        r.stderr.contains("record ") && r.stderr.contains("body byte"),
        "{}",
        r.stderr
    );
    assert!(r.stdout.is_empty());
    let mut v = good.clone();
    v[8] = 7;
    std::fs::write(&cut, &v).unwrap();
    let r = precut(&["verify", cut.to_str().unwrap()]);
    assert_eq!(r.code, Some(2));
    assert!(
        r.stderr
            .contains("header byte 8: unknown format version 7 (this build reads versions 1 to 3)"),
        "{}",
        r.stderr
    );
    std::fs::remove_file(cut).unwrap();
}

/// `--json`: exactly the documented keys; a flipped byte inside a frame of the chunked body is
/// exit 2 with the record index and the chunk's file byte, never a panic.
#[test]
fn verify_json_keys_and_a_flipped_frame_byte() {
    let r = precut(&["verify", GOLDEN, "--json"]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let v = json(&r.stdout);
    let mut keys: Vec<&str> = v.as_object().unwrap().keys().map(|k| k.as_str()).collect();
    keys.sort_unstable();
    assert_eq!(
        keys,
        [
            "cycles",
            "faults_seen",
            "first_mismatch",
            "format",
            "frames",
            "phases_seen",
            "records",
            "result",
            "truncated"
        ]
    );
    assert_eq!(v["result"], "ok");
    assert_eq!(v["format"], "v3-compact");
    assert!(v["first_mismatch"].is_null() && v["truncated"].is_null());
    assert_eq!(
        v["records"].as_u64(),
        Some(v["frames"].as_u64().unwrap() + v["cycles"].as_u64().unwrap())
    );
    // A byte in the middle of the file: inside a chunk that holds frames.
    let mut b = std::fs::read(repo().join(GOLDEN)).unwrap();
    let at = b.len() / 2;
    b[at] ^= 0x01;
    let dst = temp("flipped.trace");
    std::fs::write(&dst, &b).unwrap();
    let r = precut(&["verify", dst.to_str().unwrap(), "--json"]);
    assert_eq!(r.code, Some(2), "{}\n{}", r.stdout, r.stderr);
    assert_eq!(json(&r.stdout)["result"], "error");
    assert!(
        r.stderr.contains("record ") && r.stderr.contains("chunk at file byte"),
        "{}",
        r.stderr
    );
    std::fs::remove_file(dst).unwrap();
}

/// A compact frame whose depth image no longer rebuilds the recorded points (one pixel's
/// depth changed, the points' digest kept): exit 2, naming the record and its body byte.
#[test]
fn a_compact_frame_that_does_not_rebuild_is_a_located_error() {
    let mut r = TraceReader::new(File::open(repo().join(GOLDEN)).unwrap()).unwrap();
    let mut index = None;
    for i in 0.. {
        match r.next_record().unwrap() {
            Some(Record::Ingest { frame, .. }) if frame.depth.is_some() && i > 100 => {
                index = Some(i);
                break;
            }
            Some(Record::End { .. }) | None => break,
            Some(_) => {}
        }
    }
    let index = index.expect("no compact frame after record 100");
    let dst = temp("pixel.trace");
    altered(&repo().join(GOLDEN), &dst, index, |rec| {
        let Record::Ingest { frame, .. } = rec else {
            panic!("not a frame")
        };
        let d = frame.depth.as_mut().unwrap();
        let k = d.depth.iter().position(|z| *z > 0.0).unwrap() + 500;
        d.depth[k] = f32::from_bits(d.depth[k].to_bits() ^ 0x40);
    });
    let r = precut(&["verify", dst.to_str().unwrap(), "--json"]);
    assert_eq!(r.code, Some(2), "{}\n{}", r.stdout, r.stderr);
    let e = json(&r.stdout)["error"].as_str().unwrap().to_string();
    assert!(
        e.starts_with(&format!("record {index} at body byte "))
            && e.contains("reconstruction does not match"),
        "{e}"
    );
    std::fs::remove_file(dst).unwrap();
}

#[test]
fn record_writes_a_trace_that_verifies() {
    let out = temp("recorded.trace");
    let r = precut(&[
        "record",
        "--scene",
        "leaf-occluded",
        "--duration",
        "0.2",
        "--seed",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let v = json(&r.stdout);
    assert_eq!(v["frames"], 5);
    assert_eq!(v["cycles"], 101);
    assert_eq!(v["seed"], 3);
    assert_eq!(v["bytes"], std::fs::metadata(&out).unwrap().len());
    let r = precut(&["verify", out.to_str().unwrap()]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert_eq!(json(&r.stdout)["cycles"], 101);
    // Bad input: exit 2, nothing written.
    let bad = temp("bad.trace");
    let r = precut(&[
        "record",
        "--scene",
        "no-such-scene",
        "--out",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(r.code, Some(2));
    assert!(!bad.exists());
    std::fs::remove_file(out).unwrap();
}
