//! The controller side of one RTDE connection, without I/O: bytes in, bytes out.
//!
//! Behaviour a real client relies on, as an e-Series controller shows it:
//! - every request gets exactly one reply of the exact size, in order;
//! - setup replies list one type per requested name, `NOT_FOUND` per unknown field, and
//!   `IN_USE` for an input already written by another connection; a failed setup has recipe
//!   id 0 and defines nothing;
//! - input recipe ids (and output recipe ids) count from 1 per connection;
//! - no text message is ever sent before the client has started synchronisation;
//! - data packages leave at the requested frequency (500 Hz / divider), timestamps in 2 ms
//!   steps; when the client does not read, packages are dropped, not queued (see the I/O
//!   layer's send cap).

use std::collections::BTreeMap;

use super::robot::Robot;
use crate::ur::codec::{
    self, kind, level, split_frame, ControllerVersion, DecodeError, Direction, FieldType, Frame,
    Layout, Message, Value, VarType,
};
use crate::ur::vars::{self, Register};

/// Which connection holds which input variable (for `IN_USE`). A `BTreeMap`: deterministic.
pub type InputOwners = BTreeMap<String, u64>;

/// Highest output rate [Hz]: one package per controller cycle.
pub const MAX_FREQUENCY: f64 = 500.0;

#[derive(Clone, Debug)]
struct OutputRecipe {
    id: u8,
    names: Vec<String>,
    layout: Layout,
    /// Send every `divider` cycles.
    divider: u64,
}

#[derive(Clone, Debug)]
struct InputRecipe {
    id: u8,
    names: Vec<String>,
    regs: Vec<Option<Register>>,
    layout: Layout,
}

/// One RTDE connection's state.
pub struct Session {
    pub conn_id: u64,
    protocol: u16,
    outputs: Vec<OutputRecipe>,
    inputs: Vec<InputRecipe>,
    next_output_id: u8,
    next_input_id: u8,
    pub started: bool,
    inbuf: Vec<u8>,
    /// Set when the stream cannot continue (unframeable bytes); the I/O layer closes it.
    pub broken: Option<String>,
    controller_version: ControllerVersion,
}

impl Session {
    pub fn new(conn_id: u64, controller_version: ControllerVersion) -> Session {
        Session {
            conn_id,
            protocol: 1,
            outputs: Vec::new(),
            inputs: Vec::new(),
            next_output_id: 1,
            next_input_id: 1,
            started: false,
            inbuf: Vec::new(),
            broken: None,
            controller_version,
        }
    }

    /// Takes received bytes, handles every complete package, appends replies to `out`.
    pub fn receive(
        &mut self,
        bytes: &[u8],
        robot: &mut Robot,
        owners: &mut InputOwners,
        out: &mut Vec<u8>,
    ) {
        if self.broken.is_some() {
            return;
        }
        self.inbuf.extend_from_slice(bytes);
        let mut used_total = 0;
        loop {
            match split_frame(&self.inbuf[used_total..]) {
                Ok(Some((frame, used))) => {
                    // Copied out so that `handle` may borrow the session mutably.
                    let (k, p) = (frame.kind, frame.payload.to_vec());
                    used_total += used;
                    self.handle(
                        Frame {
                            kind: k,
                            payload: &p,
                        },
                        robot,
                        owners,
                        out,
                    );
                }
                Ok(None) => break,
                Err(e) => {
                    self.broken = Some(e.to_string());
                    break;
                }
            }
        }
        self.inbuf.drain(..used_total);
    }

    fn text(&self, msg: &str, out: &mut Vec<u8>) {
        // Never before start: a client reading its replies in order would take it for one.
        if self.started {
            let m = Message::TextMessage {
                message: msg.chars().take(255).collect(),
                source: "RTDE".into(),
                level: level::ERROR,
            };
            let _ = m.encode(out);
        }
    }

    fn reply(m: Message, out: &mut Vec<u8>) {
        // Replies are bounded well below 65,535 bytes by the request they answer; a reply
        // that would not fit is replaced by a failed setup.
        if m.encode(out).is_err() {
            let _ = Message::SetupOutputsReply {
                recipe_id: 0,
                types: vec![],
            }
            .encode(out);
        }
    }

    fn handle(
        &mut self,
        f: Frame<'_>,
        robot: &mut Robot,
        owners: &mut InputOwners,
        out: &mut Vec<u8>,
    ) {
        // Protocol version 1 sets up outputs without a frequency.
        let msg = if f.kind == kind::SETUP_OUTPUTS && self.protocol == 1 {
            std::str::from_utf8(f.payload)
                .map(|s| Message::SetupOutputs {
                    frequency: 125.0,
                    names: codec::split_csv(s).into_iter().map(str::to_owned).collect(),
                })
                .map_err(|_| DecodeError::NotText {
                    kind: f.kind,
                    offset: 3,
                })
        } else {
            Message::decode(Direction::FromClient, f)
        };
        let msg = match msg {
            Ok(m) => m,
            Err(e) => {
                // A malformed request still gets a reply of its kind where one is expected,
                // so the client does not hang; data packages are dropped with a message.
                match f.kind {
                    kind::REQUEST_PROTOCOL_VERSION => {
                        Self::reply(Message::ProtocolVersionReply { accepted: false }, out)
                    }
                    kind::SETUP_OUTPUTS => Self::reply(
                        Message::SetupOutputsReply {
                            recipe_id: 0,
                            types: vec![],
                        },
                        out,
                    ),
                    kind::SETUP_INPUTS => Self::reply(
                        Message::SetupInputsReply {
                            recipe_id: 0,
                            types: vec![],
                        },
                        out,
                    ),
                    kind::START => Self::reply(Message::StartReply { accepted: false }, out),
                    kind::PAUSE => Self::reply(Message::PauseReply { accepted: false }, out),
                    _ => self.text(&format!("rejected package: {e}"), out),
                }
                return;
            }
        };
        match msg {
            Message::RequestProtocolVersion { version } => {
                let ok = (1..=2).contains(&version) && !self.started;
                if ok {
                    self.protocol = version;
                }
                Self::reply(Message::ProtocolVersionReply { accepted: ok }, out);
            }
            Message::GetControllerVersion => {
                Self::reply(Message::ControllerVersion(self.controller_version), out)
            }
            Message::SetupOutputs { frequency, names } => {
                let types: Vec<FieldType> = names
                    .iter()
                    .map(|n| vars::output(n).map_or(FieldType::NotFound, FieldType::Known))
                    .collect();
                let freq_ok =
                    frequency.is_finite() && frequency > 0.0 && frequency <= MAX_FREQUENCY;
                let all_ok =
                    !names.is_empty() && types.iter().all(|t| matches!(t, FieldType::Known(_)));
                let id = if all_ok && freq_ok && !self.started && self.next_output_id != 0 {
                    let id = self.next_output_id;
                    self.next_output_id = self.next_output_id.wrapping_add(1);
                    let layout = Layout::new(types.iter().filter_map(known).collect());
                    let divider = (MAX_FREQUENCY / frequency).round().max(1.0) as u64;
                    self.outputs.push(OutputRecipe {
                        id,
                        names,
                        layout,
                        divider,
                    });
                    id
                } else {
                    0
                };
                Self::reply(
                    Message::SetupOutputsReply {
                        recipe_id: id,
                        types,
                    },
                    out,
                );
            }
            Message::SetupInputs { names } => {
                let types: Vec<FieldType> = names
                    .iter()
                    .map(|n| match vars::input(n) {
                        None => FieldType::NotFound,
                        Some(_) if owners.get(n).is_some_and(|c| *c != self.conn_id) => {
                            FieldType::InUse
                        }
                        Some(t) => FieldType::Known(t),
                    })
                    .collect();
                let all_ok =
                    !names.is_empty() && types.iter().all(|t| matches!(t, FieldType::Known(_)));
                let id = if all_ok && !self.started && self.next_input_id != 0 {
                    let id = self.next_input_id;
                    self.next_input_id = self.next_input_id.wrapping_add(1);
                    for n in &names {
                        owners.insert(n.clone(), self.conn_id);
                    }
                    let regs = names.iter().map(|n| Register::parse(n)).collect();
                    let layout = Layout::new(types.iter().filter_map(known).collect());
                    self.inputs.push(InputRecipe {
                        id,
                        names,
                        regs,
                        layout,
                    });
                    id
                } else {
                    0
                };
                Self::reply(
                    Message::SetupInputsReply {
                        recipe_id: id,
                        types,
                    },
                    out,
                );
            }
            Message::Start => {
                let ok = !self.outputs.is_empty() || !self.inputs.is_empty();
                self.started |= ok;
                Self::reply(Message::StartReply { accepted: ok }, out);
            }
            Message::Pause => {
                self.started = false;
                Self::reply(Message::PauseReply { accepted: true }, out);
            }
            Message::TextMessage { .. } => {}
            Message::Data { recipe_id, payload } => {
                if !self.started {
                    return; // Inputs count only while synchronised.
                }
                let Some(r) = self.inputs.iter().find(|r| r.id == recipe_id) else {
                    self.text(
                        &format!("data package for unknown input recipe {recipe_id}"),
                        out,
                    );
                    return;
                };
                let mut full = Vec::with_capacity(1 + payload.len());
                full.push(recipe_id);
                full.extend_from_slice(&payload);
                match r.layout.decode(recipe_id, &full) {
                    Ok(values) => {
                        robot.input_packages += 1;
                        let mut slider_mask = None;
                        for ((name, reg), v) in r.names.iter().zip(&r.regs).zip(values) {
                            match reg {
                                Some(reg) => robot.write_register(*reg, v),
                                None => robot.write_named_input(name, v, &mut slider_mask),
                            }
                            robot.note_input_written(*reg);
                        }
                    }
                    Err(e) => self.text(&format!("rejected data package: {e}"), out),
                }
            }
            // Controller-direction messages cannot come out of a FromClient decode.
            _ => {}
        }
    }

    /// Called once per controller cycle after the robot ticked: appends the due data
    /// packages (one per output recipe whose divider divides the cycle count).
    pub fn emit(&self, robot: &Robot, out: &mut Vec<u8>) {
        if !self.started {
            return;
        }
        for r in &self.outputs {
            if robot.ticks.checked_rem(r.divider) != Some(0) {
                continue;
            }
            let values: Vec<Value> = r
                .names
                .iter()
                .zip(&r.layout.types)
                .map(|(n, t)| robot.output(n, *t))
                .collect();
            let _ = r.layout.encode(r.id, &values, out);
        }
    }

    /// Releases this connection's inputs (on close).
    pub fn release(&self, owners: &mut InputOwners) {
        owners.retain(|_, c| *c != self.conn_id);
    }
}

/// Feeds arbitrary bytes to a fresh session in chunks and ticks in between: the fuzz entry
/// point (used by the seeded test below and by `host-driver/fuzz`).
pub fn fuzz_session(data: &[u8]) {
    let mut robot = Robot::new([0.0; 6]);
    let mut owners = InputOwners::new();
    let mut s = Session::new(
        1,
        ControllerVersion {
            major: 5,
            minor: 11,
            bugfix: 0,
            build: 0,
        },
    );
    let mut out = Vec::new();
    for chunk in data.chunks(97) {
        s.receive(chunk, &mut robot, &mut owners, &mut out);
        robot.tick();
        s.emit(&robot, &mut out);
    }
}

fn known(t: &FieldType) -> Option<VarType> {
    match t {
        FieldType::Known(v) => Some(*v),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(major: u32, minor: u32) -> ControllerVersion {
        ControllerVersion {
            major,
            minor,
            bugfix: 0,
            build: 0,
        }
    }

    fn roundtrip(s: &mut Session, r: &mut Robot, o: &mut InputOwners, m: Message) -> Vec<Message> {
        let mut req = Vec::new();
        m.encode(&mut req).unwrap();
        let mut out = Vec::new();
        s.receive(&req, r, o, &mut out);
        let mut msgs = Vec::new();
        let mut rest = &out[..];
        while let Ok(Some((f, n))) = split_frame(rest) {
            msgs.push(Message::decode(Direction::FromController, f).unwrap());
            rest = &rest[n..];
        }
        msgs
    }

    /// Session 1 of a 5.11 controller (a robot at zero, no input owned) that has accepted
    /// protocol version 2.
    fn protocol_2_session() -> (Session, Robot, InputOwners) {
        let (mut r, mut o) = (Robot::new([0.0; 6]), InputOwners::new());
        let mut s = Session::new(1, v(5, 11));
        let rep = roundtrip(
            &mut s,
            &mut r,
            &mut o,
            Message::RequestProtocolVersion { version: 2 },
        );
        assert_eq!(rep, vec![Message::ProtocolVersionReply { accepted: true }]);
        (s, r, o)
    }

    /// The replies to an RTDE_CONTROL_PACKAGE_SETUP_INPUTS of `names`.
    fn setup_inputs(
        s: &mut Session,
        r: &mut Robot,
        o: &mut InputOwners,
        names: &[&str],
    ) -> Vec<Message> {
        let names = names.iter().map(|n| n.to_string()).collect();
        roundtrip(s, r, o, Message::SetupInputs { names })
    }

    /// The one reply a SETUP_INPUTS expects: its recipe id and its fields' types.
    fn inputs_reply(recipe_id: u8, types: Vec<FieldType>) -> Vec<Message> {
        vec![Message::SetupInputsReply { recipe_id, types }]
    }

    #[test]
    fn setup_replies_per_field_and_ids_from_one() {
        let (mut r, mut o) = (Robot::new([0.0; 6]), InputOwners::new());
        let mut s = Session::new(1, v(5, 11));
        assert_eq!(
            roundtrip(
                &mut s,
                &mut r,
                &mut o,
                Message::RequestProtocolVersion { version: 2 }
            ),
            vec![Message::ProtocolVersionReply { accepted: true }]
        );
        let rep = roundtrip(
            &mut s,
            &mut r,
            &mut o,
            Message::SetupOutputs {
                frequency: 500.0,
                names: vec!["timestamp".into(), "nonsense".into(), "actual_q".into()],
            },
        );
        assert_eq!(
            rep,
            vec![Message::SetupOutputsReply {
                recipe_id: 0,
                types: vec![
                    FieldType::Known(VarType::Double),
                    FieldType::NotFound,
                    FieldType::Known(VarType::Vector6D)
                ],
            }]
        );
        for want in 1..=3u8 {
            let rep = setup_inputs(&mut s, &mut r, &mut o, &["input_int_register_0"]);
            assert_eq!(
                rep,
                inputs_reply(want, vec![FieldType::Known(VarType::Int32)])
            );
        }
        // A second connection: ids start again at 1, and the register is IN_USE.
        let mut s2 = Session::new(2, v(5, 11));
        let rep = setup_inputs(
            &mut s2,
            &mut r,
            &mut o,
            &["input_double_register_0", "input_int_register_0"],
        );
        assert_eq!(
            rep,
            inputs_reply(0, vec![FieldType::Known(VarType::Double), FieldType::InUse])
        );
        let rep = setup_inputs(&mut s2, &mut r, &mut o, &["input_double_register_0"]);
        assert_eq!(
            rep,
            inputs_reply(1, vec![FieldType::Known(VarType::Double)])
        );
        s.release(&mut o);
        let mut s3 = Session::new(3, v(5, 11));
        let rep = setup_inputs(&mut s3, &mut r, &mut o, &["input_int_register_0"]);
        assert_eq!(rep, inputs_reply(1, vec![FieldType::Known(VarType::Int32)]));
    }

    #[test]
    fn speed_slider_over_rtde_sets_speed_scaling() {
        let (mut s, mut r, mut o) = protocol_2_session();
        setup_inputs(
            &mut s,
            &mut r,
            &mut o,
            &["speed_slider_mask", "speed_slider_fraction"],
        );
        roundtrip(&mut s, &mut r, &mut o, Message::Start);
        // One input package of recipe 1: (speed_slider_mask, speed_slider_fraction).
        let slider = |s: &mut Session, r: &mut Robot, o: &mut InputOwners, mask: u32, f: f64| {
            let mut p = Vec::new();
            Value::Uint32(mask).encode(&mut p);
            Value::Double(f).encode(&mut p);
            let data = Message::Data {
                recipe_id: 1,
                payload: p,
            };
            roundtrip(s, r, o, data);
        };
        slider(&mut s, &mut r, &mut o, 1, 0.25);
        assert_eq!(r.speed_scaling(), 0.25);
        // Mask 0: the fraction is ignored.
        slider(&mut s, &mut r, &mut o, 0, 0.9);
        assert_eq!(r.speed_scaling(), 0.25);
    }

    /// Seeded random streams, including valid handshakes with corrupted tails: never a panic.
    #[test]
    fn random_bytes_never_panic_the_server() {
        use crate::ur::codec::XorShift;
        let mut r = XorShift(7);
        let mut prefix = Vec::new();
        for m in [
            Message::RequestProtocolVersion { version: 2 },
            Message::SetupOutputs {
                frequency: 500.0,
                names: vec!["timestamp".into(), "actual_q".into()],
            },
            Message::SetupInputs {
                names: vec![
                    "input_int_register_0".into(),
                    "input_double_register_0".into(),
                ],
            },
            Message::Start,
        ] {
            m.encode(&mut prefix).unwrap();
        }
        for i in 0..20_000 {
            let mut b = if i % 2 == 0 {
                prefix.clone()
            } else {
                Vec::new()
            };
            for _ in 0..r.below(300) {
                b.push(r.next_u64() as u8);
            }
            if i % 4 == 0 {
                // A plausible data package header for recipe 1.
                b.extend_from_slice(&[0, 16, b'U', 1]);
                for _ in 0..12 {
                    b.push(r.next_u64() as u8);
                }
            }
            fuzz_session(&b);
        }
    }

    #[test]
    fn no_text_before_start_and_exact_data_sizes() {
        let (mut s, mut r, mut o) = protocol_2_session();
        // A bad data package before start: silently ignored.
        assert!(roundtrip(
            &mut s,
            &mut r,
            &mut o,
            Message::Data {
                recipe_id: 9,
                payload: vec![1]
            }
        )
        .is_empty());
        roundtrip(
            &mut s,
            &mut r,
            &mut o,
            Message::SetupOutputs {
                frequency: 250.0,
                names: vec!["timestamp".into(), "actual_q".into()],
            },
        );
        assert_eq!(
            roundtrip(&mut s, &mut r, &mut o, Message::Start),
            vec![Message::StartReply { accepted: true }]
        );
        // After start, the same bad package gets a text message.
        let m = roundtrip(
            &mut s,
            &mut r,
            &mut o,
            Message::Data {
                recipe_id: 9,
                payload: vec![1],
            },
        );
        assert!(matches!(&m[..], [Message::TextMessage { .. }]));
        let mut out = Vec::new();
        let mut stamps = Vec::new();
        for _ in 0..6 {
            r.tick();
            let before = out.len();
            s.emit(&r, &mut out);
            if out.len() > before {
                assert_eq!(out.len() - before, 3 + 1 + 8 + 48);
                let (f, _) = split_frame(&out[before..]).unwrap().unwrap();
                stamps.push(f64::from_be_bytes(f.payload[1..9].try_into().unwrap()));
            }
        }
        // 250 Hz: every other cycle, 4 ms apart.
        assert_eq!(stamps.len(), 3);
        assert!((stamps[1] - stamps[0] - 0.004).abs() < 1e-9);
    }
}
