//! The one table of RTDE variable names → types, shared by the client and the emulator.
//!
//! Names and types follow UR's RTDE guide for e-Series controllers (PolyScope 5). A controller
//! answers a setup request field by field: a known name gets its type, an unknown one
//! `NOT_FOUND`, an input already claimed by another connection `IN_USE`. Both sides of precut
//! look names up here, so a client recipe and the emulator can never disagree on a type.
//!
//! The numbered families are not listed one by one: `input_int_register_N`,
//! `input_double_register_N`, `output_int_register_N`, `output_double_register_N` for
//! `N < REGISTER_COUNT`, and the single-bit registers `*_bit_register_N` for
//! `BIT_REGISTER_FIRST ≤ N < BIT_REGISTER_END` (bits 0–63 live in the two 32-bit words
//! `*_bit_registers0_to_31` and `*_bit_registers32_to_63`).

use super::codec::VarType;

/// Number of general-purpose int and double registers per direction (0–23 for the user,
/// 24–47 for fieldbus or upper-range use: UR's RTDE guide, e-Series).
pub const REGISTER_COUNT: u32 = 48;
/// The first individually addressable bit register (bits 0–63 are packed in two words).
pub const BIT_REGISTER_FIRST: u32 = 64;
/// One past the last bit register.
pub const BIT_REGISTER_END: u32 = 128;

/// Which way a variable can flow.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Controller → client only (state).
    Output,
    /// Client → controller; every input is also readable as an output.
    Input,
}

/// One entry of the table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct VarInfo {
    pub ty: VarType,
    pub dir: Direction,
}

use Direction::{Input, Output};
use VarType::*;

/// Fixed-name output variables (controller → client), with UR's types.
const OUTPUTS: &[(&str, VarType)] = &[
    ("timestamp", Double),
    ("target_q", Vector6D),
    ("target_qd", Vector6D),
    ("target_qdd", Vector6D),
    ("target_current", Vector6D),
    ("target_moment", Vector6D),
    ("actual_q", Vector6D),
    ("actual_qd", Vector6D),
    ("actual_qdd", Vector6D),
    ("actual_current", Vector6D),
    ("actual_current_window", Vector6D),
    ("actual_current_as_torque", Vector6D),
    ("actual_moment", Vector6D),
    ("joint_control_output", Vector6D),
    ("actual_TCP_pose", Vector6D),
    ("actual_TCP_speed", Vector6D),
    ("actual_TCP_force", Vector6D),
    ("target_TCP_pose", Vector6D),
    ("target_TCP_speed", Vector6D),
    ("actual_digital_input_bits", Uint64),
    ("joint_temperatures", Vector6D),
    ("actual_execution_time", Double),
    ("robot_mode", Int32),
    ("joint_mode", Vector6Int32),
    ("safety_mode", Int32),
    ("safety_status", Int32),
    ("actual_tool_accelerometer", Vector3D),
    ("speed_scaling", Double),
    ("target_speed_fraction", Double),
    ("actual_momentum", Double),
    ("actual_main_voltage", Double),
    ("actual_robot_voltage", Double),
    ("actual_robot_current", Double),
    ("actual_joint_voltage", Vector6D),
    ("actual_digital_output_bits", Uint64),
    ("runtime_state", Uint32),
    ("elbow_position", Vector3D),
    ("elbow_velocity", Vector3D),
    ("robot_status_bits", Uint32),
    ("safety_status_bits", Uint32),
    ("analog_io_types", Uint32),
    ("standard_analog_input0", Double),
    ("standard_analog_input1", Double),
    ("standard_analog_output0", Double),
    ("standard_analog_output1", Double),
    ("io_current", Double),
    ("euromap67_input_bits", Uint32),
    ("euromap67_output_bits", Uint32),
    ("euromap67_24V_voltage", Double),
    ("euromap67_24V_current", Double),
    ("tool_mode", Uint32),
    ("tool_analog_input_types", Uint32),
    ("tool_analog_input0", Double),
    ("tool_analog_input1", Double),
    ("tool_output_voltage", Int32),
    ("tool_output_current", Double),
    ("tool_temperature", Double),
    ("tcp_force_scalar", Double),
    ("output_bit_registers0_to_31", Uint32),
    ("output_bit_registers32_to_63", Uint32),
    ("tool_output_mode", Uint8),
    ("tool_digital_output0_mode", Uint8),
    ("tool_digital_output1_mode", Uint8),
    ("payload", Double),
    ("payload_cog", Vector3D),
    ("payload_inertia", Vector6D),
    ("script_control_line", Uint32),
    ("ft_raw_wrench", Vector6D),
    ("joint_position_deviation_ratio", Double),
    ("collision_detection_ratio", Double),
    ("time_scale_source", Int32),
    ("tcp_offset", Vector6D),
];

/// Fixed-name input variables (client → controller), with UR's types.
const INPUTS: &[(&str, VarType)] = &[
    ("speed_slider_mask", Uint32),
    ("speed_slider_fraction", Double),
    ("standard_digital_output_mask", Uint8),
    ("standard_digital_output", Uint8),
    ("configurable_digital_output_mask", Uint8),
    ("configurable_digital_output", Uint8),
    ("tool_digital_output_mask", Uint8),
    ("tool_digital_output", Uint8),
    ("standard_analog_output_mask", Uint8),
    ("standard_analog_output_type", Uint8),
    ("standard_analog_output_0", Double),
    ("standard_analog_output_1", Double),
    ("input_bit_registers0_to_31", Uint32),
    ("input_bit_registers32_to_63", Uint32),
    ("external_force_torque", Vector6D),
    ("payload_mass", Double),
    ("payload_cog", Vector3D),
    ("payload_inertia", Vector6D),
];

/// Parses `prefix` + a decimal index in `[lo, hi)`; no sign, no leading zeros except "0".
fn numbered(name: &str, prefix: &str, lo: u32, hi: u32) -> Option<u32> {
    let digits = name.strip_prefix(prefix)?;
    if digits.is_empty() || digits.len() > 3 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    if digits.len() > 1 && digits.starts_with('0') {
        return None;
    }
    let n: u32 = digits.parse().ok()?;
    (lo..hi).contains(&n).then_some(n)
}

/// A general-purpose register, parsed from its name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Register {
    InputInt(u32),
    InputDouble(u32),
    InputBit(u32),
    OutputInt(u32),
    OutputDouble(u32),
    OutputBit(u32),
}

impl Register {
    /// Recognises the numbered register families.
    pub fn parse(name: &str) -> Option<Register> {
        let r = REGISTER_COUNT;
        let (b0, b1) = (BIT_REGISTER_FIRST, BIT_REGISTER_END);
        if let Some(n) = numbered(name, "input_int_register_", 0, r) {
            return Some(Register::InputInt(n));
        }
        if let Some(n) = numbered(name, "input_double_register_", 0, r) {
            return Some(Register::InputDouble(n));
        }
        if let Some(n) = numbered(name, "input_bit_register_", b0, b1) {
            return Some(Register::InputBit(n));
        }
        if let Some(n) = numbered(name, "output_int_register_", 0, r) {
            return Some(Register::OutputInt(n));
        }
        if let Some(n) = numbered(name, "output_double_register_", 0, r) {
            return Some(Register::OutputDouble(n));
        }
        if let Some(n) = numbered(name, "output_bit_register_", b0, b1) {
            return Some(Register::OutputBit(n));
        }
        None
    }

    fn info(self) -> VarInfo {
        let (ty, dir) = match self {
            Register::InputInt(_) => (Int32, Input),
            Register::InputDouble(_) => (Double, Input),
            Register::InputBit(_) => (Bool, Input),
            Register::OutputInt(_) => (Int32, Output),
            Register::OutputDouble(_) => (Double, Output),
            Register::OutputBit(_) => (Bool, Output),
        };
        VarInfo { ty, dir }
    }
}

/// Looks a name up as an **input** (a variable a client may write). `None` = `NOT_FOUND`.
pub fn input(name: &str) -> Option<VarType> {
    if let Some(&(_, ty)) = INPUTS.iter().find(|(n, _)| *n == name) {
        return Some(ty);
    }
    match Register::parse(name).map(Register::info) {
        Some(VarInfo { ty, dir: Input }) => Some(ty),
        _ => None,
    }
}

/// Looks a name up as an **output** (a variable a client may read; inputs are readable too).
/// `None` = `NOT_FOUND`.
pub fn output(name: &str) -> Option<VarType> {
    if let Some(&(_, ty)) = OUTPUTS.iter().find(|(n, _)| *n == name) {
        return Some(ty);
    }
    if let Some(&(_, ty)) = INPUTS.iter().find(|(n, _)| *n == name) {
        return Some(ty);
    }
    Register::parse(name).map(|r| r.info().ty)
}

/// Every fixed-name output (for tests and documentation).
pub fn fixed_outputs() -> impl Iterator<Item = (&'static str, VarType)> {
    OUTPUTS.iter().copied()
}

/// Every fixed-name input.
pub fn fixed_inputs() -> impl Iterator<Item = (&'static str, VarType)> {
    INPUTS.iter().copied()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_recipe_precut_needs_is_in_the_table() {
        for (name, ty) in [
            ("timestamp", Double),
            ("actual_q", Vector6D),
            ("actual_qd", Vector6D),
            ("actual_TCP_pose", Vector6D),
            ("actual_TCP_force", Vector6D),
            ("robot_mode", Int32),
            ("safety_mode", Int32),
            ("safety_status_bits", Uint32),
            ("runtime_state", Uint32),
            ("robot_status_bits", Uint32),
            ("speed_scaling", Double),
            ("target_speed_fraction", Double),
            ("output_int_register_0", Int32),
            ("output_double_register_47", Double),
            ("joint_mode", Vector6Int32),
            ("actual_digital_input_bits", Uint64),
            ("elbow_position", Vector3D),
            ("tool_output_mode", Uint8),
            ("output_bit_register_64", Bool),
        ] {
            assert_eq!(output(name), Some(ty), "{name}");
        }
        assert_eq!(input("input_int_register_0"), Some(Int32));
        assert_eq!(input("input_double_register_23"), Some(Double));
        assert_eq!(input("input_bit_register_127"), Some(Bool));
        assert_eq!(input("speed_slider_fraction"), Some(Double));
        // Inputs are readable as outputs.
        assert_eq!(output("input_int_register_5"), Some(Int32));
    }

    #[test]
    fn unknown_and_out_of_range_names_are_not_found() {
        for name in [
            "",
            "actual_Q",
            "input_int_register_48",
            "input_int_register_",
            "input_int_register_-1",
            "input_int_register_01",
            "input_int_register_+1",
            "input_bit_register_63",
            "input_bit_register_128",
            "output_int_register_1000",
            "timestamp ",
        ] {
            assert_eq!(output(name), None, "{name:?}");
            assert_eq!(input(name), None, "{name:?}");
        }
        // Outputs are not writable.
        assert_eq!(input("actual_q"), None);
        assert_eq!(input("output_int_register_0"), None);
    }

    #[test]
    fn no_name_is_listed_twice_with_different_types() {
        for (n, t) in fixed_outputs() {
            assert_eq!(fixed_outputs().filter(|(m, _)| *m == n).count(), 1, "{n}");
            if let Some(ti) = input(n) {
                assert_eq!(ti, t, "{n} differs between directions");
            }
        }
        for (n, _) in fixed_inputs() {
            assert_eq!(fixed_inputs().filter(|(m, _)| *m == n).count(), 1, "{n}");
        }
    }
}
