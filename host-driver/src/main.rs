//! `precut`: the command-line front of the controller. Each subcommand parses its arguments,
//! calls one library function of `precut_host::cli` and prints one JSON object on stdout.
//! Bad input: a message naming what is wrong on stderr, exit code 2, nothing on stdout.

use std::io::Write;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use precut_host::cli;

#[derive(Parser, Debug)]
#[command(
    name = "precut",
    version,
    about = "Bimanual crop manipulation to the pre-cut state"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

// Parsed once at start and matched once: the size of the largest variant (`run`'s arguments)
// costs nothing, so it is not boxed.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand, Debug)]
enum Command {
    /// Eq. (1) of one UR5e arm: tool pose T, Jacobian J and (with --twist) qdot = J†V.
    Kinematics(cli::kinematics::Args),
    /// WCET benchmark of step and ingest_frame: percentiles, instruction counts, stack, size.
    Bench(cli::bench::Args),
    /// Parse and validate a configuration; print every value as JSON.
    CheckConfig(cli::check_config::Args),
    /// One camera frame through the perception (§III-A): stem model, free space, p_gd.
    Perceive(cli::perceive::Args),
    /// The camera and grasping laws (eqs. 5-18) on one STATE file: V_cr, V_cu, V_c, V_g,
    /// V_c_coupled, theta, e_fg.
    Laws {
        /// STATE.json: camera, gripper, roi_center, stem, obstacles, force, stem_base, target,
        /// force_integral.
        #[arg(long)]
        input: std::path::PathBuf,
        /// Configuration (default: fixtures/config/paper.json).
        #[arg(long)]
        config: Option<std::path::PathBuf>,
    },
    /// Capsules of both arms and the cell at two joint positions, and their closest pair.
    Clearance(cli::clearance::Args),
    /// Run a UR e-Series controller emulator (RTDE, Dashboard, script port) on loopback.
    EmulateUr(cli::emulate_ur::EmulateUrArgs),
    /// Talk to a UR arm.
    #[command(subcommand)]
    Ur(cli::ur_check::UrCommand),
    /// The deployment: both arms, the camera and the 500 Hz real-time loop, to the pre-cut
    /// state. Exit codes: 0 done, 10 core fault, 11 link lost, 12 arm stalled, 13 protective
    /// stop, 14 control program stopped, 15 deadline misses, 16 camera, 17 camera lost,
    /// 18 camera message malformed, 130 SIGINT, 143 SIGTERM.
    Run(cli::run::RunArgs),
    /// RealSense recordings: info, decimation, point clouds.
    Camera(cli::camera::CameraArgs),
    /// Robustness campaign: plan, run (local pool, shards), run-task (for Ray), report.
    #[command(subcommand)]
    Campaign(cli::campaign::CampaignCommand),
    /// Replay a RealSense recording through the core's perception (JSON Lines, one per frame).
    Replay(Box<cli::replay::ReplayArgs>),
    /// The whole task on a simulated copy of the paper's lab set-up: trace.csv, summary.json
    /// and the paper's figures; exit 0 when the pre-cut state is reached, 1 when not.
    Sim(cli::sim::Args),
    /// Record a golden per-cycle trace of a simulated run: every core input and output.
    Record(cli::record::Args),
    /// Replay a golden trace through the core; exit 0 when every output matches bit for bit,
    /// 1 at the first mismatch, 2 on a malformed file.
    Verify(cli::verify::Args),
}

/// Runs a subcommand that prints its own output; exit code 2 on bad input, 1 on other errors.
fn finish_unit(result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("precut: {e:#}");
            ExitCode::from(precut_host::error::exit_code(&e))
        }
    }
}

/// Prints the JSON result (whole, or nothing) or the error; exit code 2 on bad input.
fn finish<E: std::fmt::Display>(result: Result<serde_json::Value, E>) -> ExitCode {
    match result {
        Ok(value) => {
            let mut text = value.to_string();
            text.push('\n');
            match std::io::stdout().lock().write_all(text.as_bytes()) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("error: cannot write the result: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

/// Prints the run's summary (also after a fault) and exits with its code.
fn finish_run(result: anyhow::Result<cli::run::RunResult>) -> ExitCode {
    match result {
        Ok(r) => {
            let text = r.summary.to_string() + "\n";
            if let Err(e) = std::io::stdout().lock().write_all(text.as_bytes()) {
                eprintln!("error: cannot write the result: {e}");
            }
            ExitCode::from(r.exit_code)
        }
        Err(e) => finish_unit(Err(e)),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Kinematics(args) => finish(cli::kinematics::run(&args)),
        Command::Bench(args) => cli::bench::execute(&args),
        Command::CheckConfig(args) => finish(cli::check_config::run_cli(&args)),
        Command::Perceive(args) => finish(cli::perceive::run_cli(&args)),
        Command::Laws { input, config } => {
            finish(cli::laws::run(&input, config.as_deref()).map_err(|e| std::format!("{e:#}")))
        }
        Command::Clearance(args) => finish(cli::clearance::run(&args)),
        Command::EmulateUr(a) => finish_unit(cli::emulate_ur::run(a)),
        Command::Ur(c) => finish_unit(cli::ur_check::run(c)),
        Command::Run(a) => finish_run(cli::run::run(a)),
        // Every camera error is about the input (file or argument): exit code 2.
        Command::Campaign(c) => cli::campaign::main(c),
        Command::Camera(a) => match cli::camera::run(a) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::from(2)
            }
        },
        // Every replay error is about the input (recording, joints, configuration): exit 2.
        Command::Replay(a) => match cli::replay::run(*a) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::from(2)
            }
        },
        Command::Sim(a) => cli::sim::main(&a),
        Command::Record(a) => match cli::record::run(&a) {
            Ok((summary, line)) => {
                let code = finish(Ok::<_, String>(summary));
                eprintln!("{line}");
                code
            }
            Err(e) => finish(Err(std::format!("{e:#}"))),
        },
        Command::Verify(a) => cli::verify::main(&a),
    }
}
