//! Following an RTDE stream from the side: the client's output setup (`O`: frequency and
//! names) and the arm's reply (`O`: recipe id and types) give each output recipe's field
//! offsets, so that a flip can hit a named field of a data package (`U`).

use std::collections::BTreeMap;

use super::{FlipField, Rng};
use crate::ur::codec::{self, kind, Direction, FieldType, Message, VarType};

/// Where one field lies in a data package's payload (after the recipe id) [bytes].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FieldAt {
    pub offset: usize,
    /// Element size (8 for doubles, 4 for INT32) and count.
    pub elem: usize,
    pub count: usize,
}

/// The joint-space limits the loop's speedj commands must keep (the configuration's).
#[derive(Clone, Copy, Debug)]
pub struct CommandLimits {
    pub qd_max: [f64; 6],
    pub qdd_max: [f64; 6],
    pub dt: f64,
    /// The stop's speedj acceleration (`--stop-accel`): that speedj (to 0) is not checked.
    pub stop_accel: f64,
}

/// The loop's speedj commands on one connection, as they went to the arm.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct CommandStats {
    pub speedj: u64,
    /// Commands with some |qd_i| > qd_max_i, or |qd_i − previous qd_i| > qdd_max_i · dt.
    pub speed_violations: u64,
    pub accel_violations: u64,
    /// Commands beyond a limit while the arms' true clearance was inside
    /// `clearance.clearance_influence` (the monitor, [`super::proxy::Clock::in_damper`]), where
    /// the core's clearance damper may reshape the command. Counted here instead of in the two
    /// counts above, so a report can say where a violation happened; the core limits a damped
    /// command's acceleration as well, so these are violations too.
    pub damped: u64,
    /// The largest |qd_i| / qd_max_i and |Δqd_i| / (qdd_max_i · dt).
    pub max_speed_ratio: f64,
    pub max_accel_ratio: f64,
    /// The first violation: when [s from the run's start], the command and the one before it.
    pub first_violation: Option<(f64, [f64; 6], [f64; 6])>,
}

impl CommandStats {
    pub fn merge(&mut self, o: &CommandStats) {
        self.speedj += o.speedj;
        self.speed_violations += o.speed_violations;
        self.accel_violations += o.accel_violations;
        self.damped += o.damped;
        self.max_speed_ratio = self.max_speed_ratio.max(o.max_speed_ratio);
        self.max_accel_ratio = self.max_accel_ratio.max(o.max_accel_ratio);
        if let Some(v) = o.first_violation {
            if self.first_violation.is_none_or(|w| v.0 < w.0) {
                self.first_violation = Some(v);
            }
        }
    }
}

/// The state of one RTDE connection as seen by the proxy.
#[derive(Debug, Default)]
pub struct Tap {
    up: Vec<u8>,
    down: Vec<u8>,
    pending_names: Vec<String>,
    pending_inputs: Vec<String>,
    /// The command recipe: its id and the offsets of the command id and its 8 doubles.
    input: Option<(u8, usize, [usize; 8])>,
    limits: Option<CommandLimits>,
    clock: Option<super::proxy::Clock>,
    last_qd: Option<[f64; 6]>,
    pub commands: CommandStats,
    /// Recipe id → (name → place).
    recipes: BTreeMap<u8, BTreeMap<String, FieldAt>>,
    /// The stream could not be framed (a size field below the header): forward as is.
    broken: bool,
    /// Data packages seen from the arm, and flips made.
    pub packages: u64,
    pub flips: u64,
}

impl Tap {
    /// A tap that checks the loop's speedj commands against `limits`.
    pub fn checking(limits: Option<CommandLimits>, clock: super::proxy::Clock) -> Tap {
        Tap {
            limits,
            clock: Some(clock),
            ..Tap::default()
        }
    }

    /// A command package (client → arm) of the command recipe: check a speedj.
    fn note_command(&mut self, payload: &[u8]) {
        let (Some((id, at_cmd, at_args)), Some(lim)) = (self.input, self.limits) else {
            return;
        };
        if payload.first() != Some(&id) {
            return;
        }
        let p = &payload[1..];
        let int = |o: usize| {
            p.get(o..o + 4)
                .map(|b| i32::from_be_bytes([b[0], b[1], b[2], b[3]]))
        };
        let dbl = |o: usize| {
            p.get(o..o + 8)
                .map(|b| f64::from_be_bytes(std::array::from_fn(|i| b[i])))
        };
        if int(at_cmd) != Some(crate::ur::script::CMD_SPEEDJ) {
            return;
        }
        let Some(args) = at_args
            .iter()
            .map(|o| dbl(*o))
            .collect::<Option<Vec<f64>>>()
        else {
            return;
        };
        if let Some(c) = &self.clock {
            c.note_motion();
        }
        if args[6] == lim.stop_accel {
            return;
        }
        let qd: [f64; 6] = std::array::from_fn(|i| args[i]);
        let c = &mut self.commands;
        c.speedj += 1;
        let mut over_v = false;
        let mut over_a = false;

        for i in 0..6 {
            let r = qd[i].abs() / lim.qd_max[i];
            c.max_speed_ratio = c.max_speed_ratio.max(r);
            over_v |= r > 1.0 + 1e-9;
            if let Some(q0) = self.last_qd {
                let r = (qd[i] - q0[i]).abs() / (lim.qdd_max[i] * lim.dt);
                c.max_accel_ratio = c.max_accel_ratio.max(r);
                over_a |= r > 1.0 + 1e-9;
            }
        }
        let damped = (over_v || over_a) && self.clock.is_some_and(|k| k.in_damper());
        if damped {
            c.damped += 1;
        } else {
            c.speed_violations += u64::from(over_v);
            c.accel_violations += u64::from(over_a);
        }
        if (over_v || over_a) && c.first_violation.is_none() {
            let t = self.clock.map_or(f64::NAN, |k| k.secs());
            c.first_violation = Some((t, qd, self.last_qd.unwrap_or_default()));
        }
        self.last_qd = Some(qd);
    }

    /// Client → arm bytes: notes the output setup request. Returns the bytes to forward (all).
    pub fn to_arm(&mut self, bytes: &[u8]) {
        if self.broken {
            return;
        }
        self.up.extend_from_slice(bytes);
        let mut at = 0;
        while let Ok(Some((f, used))) = codec::split_frame(&self.up[at..]) {
            match f.kind {
                kind::SETUP_OUTPUTS => {
                    if let Ok(Message::SetupOutputs { names, .. }) =
                        Message::decode(Direction::FromClient, f)
                    {
                        self.pending_names = names;
                    }
                }
                kind::SETUP_INPUTS => {
                    if let Ok(Message::SetupInputs { names }) =
                        Message::decode(Direction::FromClient, f)
                    {
                        self.pending_inputs = names;
                    }
                }
                kind::DATA_PACKAGE => {
                    let payload = f.payload.to_vec();
                    self.note_command(&payload);
                }
                _ => {}
            }
            at += used;
        }
        self.up.drain(..at);
    }

    /// Arm → client bytes: appends the complete packages to `out` (flipping one bit of
    /// `flip`'s field in a data package when `flip` says so), keeps an incomplete tail.
    pub fn from_arm(
        &mut self,
        bytes: &[u8],
        out: &mut Vec<u8>,
        mut flip: Option<(FlipField, u32, &mut Rng)>,
    ) {
        if self.broken {
            out.extend_from_slice(bytes);
            return;
        }
        self.down.extend_from_slice(bytes);
        let mut at = 0;
        loop {
            let next =
                codec::split_frame(&self.down[at..]).map(|o| o.map(|(f, used)| (f.kind, used)));
            match next {
                Ok(Some((k, used))) => {
                    let start = out.len();
                    out.extend_from_slice(&self.down[at..at + used]);
                    match k {
                        kind::SETUP_OUTPUTS | kind::SETUP_INPUTS => {
                            let pkg = self.down[at..at + used].to_vec();
                            if let Ok(Some((f, _))) = codec::split_frame(&pkg) {
                                if k == kind::SETUP_OUTPUTS {
                                    self.note_reply(f);
                                } else {
                                    self.note_input_reply(f);
                                }
                            }
                        }
                        kind::DATA_PACKAGE => {
                            self.packages += 1;
                            if let Some((field, per, rng)) = flip.as_mut() {
                                if rng.below(u64::from(*per)) == 0 {
                                    let pkg = &mut out[start..start + used];
                                    if self.flip(pkg, *field, rng) {
                                        self.flips += 1;
                                    }
                                }
                            }
                        }
                        _ => {}
                    }
                    at += used;
                }
                Ok(None) => break,
                Err(_) => {
                    self.broken = true;
                    out.extend_from_slice(&self.down[at..]);
                    at = self.down.len();
                    break;
                }
            }
        }
        self.down.drain(..at);
    }

    fn note_reply(&mut self, f: codec::Frame<'_>) {
        let Ok(Message::SetupOutputsReply { recipe_id, types }) =
            Message::decode(Direction::FromController, f)
        else {
            return;
        };
        let mut map = BTreeMap::new();
        let mut offset = 0;
        for (name, ty) in self.pending_names.iter().zip(types.iter()) {
            let FieldType::Known(t) = ty else { return };
            let size = t.size();
            let elem = match t {
                VarType::Vector6D | VarType::Vector3D => 8,
                VarType::Vector6Int32 | VarType::Vector6Uint32 => 4,
                _ => size,
            };
            map.insert(
                name.clone(),
                FieldAt {
                    offset,
                    elem,
                    count: size / elem.max(1),
                },
            );
            offset += size;
        }
        self.recipes.insert(recipe_id, map);
    }

    fn note_input_reply(&mut self, f: codec::Frame<'_>) {
        let Ok(Message::SetupInputsReply { recipe_id, types }) =
            Message::decode(Direction::FromController, f)
        else {
            return;
        };
        let mut offset = 0;
        let (mut at_cmd, mut at_args) = (None, [usize::MAX; 8]);
        for (name, ty) in self.pending_inputs.iter().zip(types.iter()) {
            let FieldType::Known(t) = ty else { return };
            if name == "input_int_register_0" {
                at_cmd = Some(offset);
            }
            if let Some(k) = name
                .strip_prefix("input_double_register_")
                .and_then(|k| k.parse::<usize>().ok())
                .filter(|k| *k < 8)
            {
                at_args[k] = offset;
            }
            offset += t.size();
        }
        if let (Some(c), true) = (at_cmd, at_args.iter().all(|o| *o != usize::MAX)) {
            self.input = Some((recipe_id, c, at_args));
        }
    }

    /// The place of `name` in recipe `id`'s packages.
    pub fn field(&self, id: u8, name: &str) -> Option<FieldAt> {
        self.recipes.get(&id)?.get(name).copied()
    }

    /// Flips one random bit of one random element of `field` in the package `pkg` (header
    /// included). `false` when the package's recipe has no such field.
    fn flip(&self, pkg: &mut [u8], field: FlipField, rng: &mut Rng) -> bool {
        let Some(&id) = pkg.get(codec::HEADER_LEN) else {
            return false;
        };
        let Some(at) = self.field(id, field.name()) else {
            return false;
        };
        let e = rng.below(at.count as u64) as usize;
        let bit = rng.below(8 * at.elem as u64) as usize;
        // Big-endian: bit b of an element lives in its byte (elem − 1 − b/8).
        let byte = codec::HEADER_LEN + 1 + at.offset + at.elem * e + (at.elem - 1 - bit / 8);
        match pkg.get_mut(byte) {
            Some(b) => {
                *b ^= 1 << (bit % 8);
                true
            }
            None => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A handshake, then a data package: the flip lands in `actual_q` and nowhere else.
    #[test]
    fn flips_hit_the_named_field_only() {
        let mut tap = Tap::default();
        let mut up = Vec::new();
        Message::SetupOutputs {
            frequency: 500.0,
            names: vec!["timestamp".into(), "actual_q".into(), "robot_mode".into()],
        }
        .encode(&mut up)
        .unwrap();
        // Split anywhere: the tap reassembles.
        tap.to_arm(&up[..5]);
        tap.to_arm(&up[5..]);
        let mut down = Vec::new();
        Message::SetupOutputsReply {
            recipe_id: 1,
            types: vec![
                FieldType::Known(VarType::Double),
                FieldType::Known(VarType::Vector6D),
                FieldType::Known(VarType::Int32),
            ],
        }
        .encode(&mut down)
        .unwrap();
        let mut payload = vec![1u8];
        for v in [1.5f64, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6] {
            payload.extend_from_slice(&v.to_be_bytes());
        }
        payload.extend_from_slice(&7i32.to_be_bytes());
        codec::write_frame(kind::DATA_PACKAGE, &payload, &mut down).unwrap();
        let mut out = Vec::new();
        let mut rng = Rng::new(3);
        let half = down.len() - 10;
        tap.from_arm(&down[..half], &mut out, None);
        tap.from_arm(
            &down[half..],
            &mut out,
            Some((FlipField::ActualQ, 1, &mut rng)),
        );
        assert_eq!(out.len(), down.len());
        assert_eq!(tap.field(1, "actual_q").unwrap().offset, 8);
        assert_eq!((tap.packages, tap.flips), (1, 1));
        let diff: Vec<usize> = (0..out.len()).filter(|&i| out[i] != down[i]).collect();
        assert_eq!(diff.len(), 1);
        let pkg0 = down.len() - (3 + payload.len());
        let in_payload = diff[0] - pkg0 - 3 - 1;
        assert!((8..56).contains(&in_payload), "byte {in_payload}");
        assert_eq!((out[diff[0]] ^ down[diff[0]]).count_ones(), 1);
    }
}
