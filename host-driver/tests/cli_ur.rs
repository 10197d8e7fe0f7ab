//! The `precut` binary's UR subcommands: `ur check` against an in-process emulator, and
//! `emulate-ur` as a process. Every spawned process has a hard time limit and is killed by
//! its handle (its PID) when it overruns.

mod common;

use std::net::{IpAddr, Ipv4Addr, TcpListener};
use std::path::Path;
use std::process::Output;
use std::time::Duration;

use precut_host::ur::emulator::{spawn_realtime, EmulatorConfig};

const LOCAL: IpAddr = IpAddr::V4(Ipv4Addr::LOCALHOST);

/// Runs the binary with a hard time limit.
fn precut(args: &[&str], limit: Duration) -> Output {
    common::precut_output(args, Path::new("."), limit)
}

/// `precut ur check --host 127.0.0.1` on the RTDE and script ports `ports`, and `more`.
fn ur_check(ports: &(String, String), more: &[&str], limit: Duration) -> Output {
    let mut args = vec!["ur", "check", "--host", "127.0.0.1"];
    args.extend(["--rtde-port", &ports.0, "--script-port", &ports.1]);
    args.extend(more);
    precut(&args, limit)
}

/// The stdout of a run that succeeded, as JSON.
fn json_of(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn ur_check_prints_the_commissioning_json() {
    let emu = spawn_realtime(&EmulatorConfig::ephemeral(LOCAL), Duration::from_secs(60)).unwrap();
    let ports = (
        emu.addrs.rtde.port().to_string(),
        emu.addrs.script.port().to_string(),
    );
    let v = json_of(&ur_check(&ports, &[], Duration::from_secs(20)));
    assert_eq!(v["controller_version"], "5.11.1.108318");
    assert_eq!(v["robot_mode"], 7);
    assert_eq!(v["safety_mode"], 1);
    assert!(v["runtime_state"].is_u64());
    assert_eq!(v["actual_q"].as_array().unwrap().len(), 6);
    assert!(v.get("final_actual_q").is_none());

    let out = ur_check(
        &ports,
        &[
            "--speedj",
            "0.2,0,0,0,0,-0.1",
            "--seconds",
            "0.5",
            "--acceleration",
            "2",
            "--stall-cycles",
            "500",
        ],
        Duration::from_secs(30),
    );
    let v = json_of(&out);
    let q = |k: &str, i: usize| v[k][i].as_f64().unwrap();
    let d0 = q("final_actual_q", 0) - q("actual_q", 0);
    let d5 = q("final_actual_q", 5) - q("actual_q", 5);
    assert!((d0 - 0.1).abs() < 0.05, "joint 1 moved {d0}");
    assert!((d5 + 0.05).abs() < 0.025, "joint 6 moved {d5}");
    assert_eq!(q("final_actual_q", 2), q("actual_q", 2));
}

#[test]
fn ur_check_bad_input_exits_2_and_names_the_field() {
    let out = precut(
        &["ur", "check", "--host", "127.0.0.1", "--speedj", "1,2,3"],
        Duration::from_secs(10),
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected 6"));
    let out = precut(
        &[
            "ur",
            "check",
            "--host",
            "127.0.0.1",
            "--speedj",
            "0,0,0,0,0,9",
        ],
        Duration::from_secs(10),
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("joint 6"));
}

#[test]
fn ur_check_refused_connection_is_a_clear_error() {
    let port = TcpListener::bind((LOCAL, 0))
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
        .to_string();
    let out = precut(
        &["ur", "check", "--host", "127.0.0.1", "--rtde-port", &port],
        Duration::from_secs(10),
    );
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("cannot connect to the RTDE server") && err.contains(&port),
        "{err}"
    );
}

#[test]
fn emulate_ur_serves_and_stops_by_itself() {
    let out = precut(
        &[
            "emulate-ur",
            "--host",
            "127.0.0.1",
            "--rtde-port",
            "0",
            "--dashboard-port",
            "0",
            "--script-port",
            "0",
            "--q0",
            "0,-1.5,1.5,-1.5,-1.5,0",
            "--max-seconds",
            "0.5",
        ],
        Duration::from_secs(10),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let mut lines = text.lines();
    let start: serde_json::Value = serde_json::from_str(lines.next().unwrap()).unwrap();
    assert!(start["rtde"].as_str().unwrap().starts_with("127.0.0.1:"));
    let end: serde_json::Value = serde_json::from_str(lines.next().unwrap()).unwrap();
    assert_eq!(end["stopped"], true);
    assert!(
        end["ticks"].as_u64().unwrap() > 50,
        "about 250 ticks in 0.5 s"
    );
    let out = precut(
        &["emulate-ur", "--host", "10.0.0.1", "--max-seconds", "1"],
        Duration::from_secs(10),
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("loopback"));
}
