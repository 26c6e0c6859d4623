//! RTDE: every packet survives encode → frame → decode in both protocol versions and any
//! split of the stream; a million random, truncated and oversized packets make neither side
//! panic; a client and the server agree on 127.0.0.1 (version fallback, NOT_FOUND, IN_USE,
//! 500 Hz outputs, inputs reaching the controller), and a garbage peer is dropped.

use std::net::TcpListener;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use calm::rtde::{
    answer, output_kind, Controller, Direction, Framer, Kind, Packet, Recipe, RtdeClient,
    RtdeServer, ServerConfig, Side, Value, MAX_PACKET,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn samples() -> Vec<(Packet, Direction)> {
    use Direction::*;
    vec![
        (Packet::RequestProtocolVersion(2), ToController),
        (Packet::ProtocolVersionAccepted(true), ToClient),
        (Packet::GetControllerVersion, ToController),
        (
            Packet::ControllerVersion {
                major: 5,
                minor: 21,
                bugfix: 3,
                build: 1234,
            },
            ToClient,
        ),
        (
            Packet::Text {
                message: "hello".into(),
                source: "calm".into(),
                level: 2,
            },
            ToClient,
        ),
        (
            Packet::SetupOutputs {
                frequency: Some(500.0),
                names: vec!["timestamp".into(), "actual_q".into()],
            },
            ToController,
        ),
        (
            Packet::SetupOutputsReply {
                recipe: Some(1),
                types: vec!["DOUBLE".into(), "VECTOR6D".into()],
            },
            ToClient,
        ),
        (
            Packet::SetupInputs {
                names: vec!["input_int_register_0".into()],
            },
            ToController,
        ),
        (
            Packet::SetupInputsReply {
                recipe: 1,
                types: vec!["INT32".into()],
            },
            ToClient,
        ),
        (Packet::Start, ToController),
        (Packet::StartReply(true), ToClient),
        (Packet::Pause, ToController),
        (Packet::PauseReply(false), ToClient),
        (
            Packet::Data {
                recipe: 1,
                payload: vec![1, 2, 3, 4],
            },
            ToController,
        ),
        (
            Packet::Data {
                recipe: 1,
                payload: (0..200).map(|i| i as u8).collect(),
            },
            ToClient,
        ),
    ]
}

/// Protocol 1 drops the frequency, the output recipe id and the text source.
fn as_v1(p: &Packet) -> Packet {
    match p.clone() {
        Packet::SetupOutputs { names, .. } => Packet::SetupOutputs {
            frequency: None,
            names,
        },
        Packet::SetupOutputsReply { types, .. } => Packet::SetupOutputsReply {
            recipe: None,
            types,
        },
        Packet::Text { message, level, .. } => Packet::Text {
            message,
            source: String::new(),
            level,
        },
        // Protocol 1's output packages have no recipe id.
        Packet::Data { payload, recipe } if recipe != 1 || payload.len() == 200 => {
            Packet::Data { recipe: 0, payload }
        }
        other => other,
    }
}

#[test]
fn every_packet_round_trips_through_any_split_of_the_stream() {
    for version in [1u16, 2] {
        let all = samples();
        let mut stream = vec![];
        for (p, _) in &all {
            let p = if version == 1 { as_v1(p) } else { p.clone() };
            stream.extend(p.encode(version).unwrap());
        }
        // Whole, byte by byte, and in uneven chunks.
        for chunk in [stream.len(), 1, 7] {
            let mut f = Framer::new();
            let mut got = vec![];
            for c in stream.chunks(chunk) {
                f.push(c);
                while let Some((code, payload)) = f.next_frame().unwrap() {
                    got.push((code, payload));
                }
            }
            assert_eq!(got.len(), all.len(), "v{version}, chunks of {chunk}");
            assert_eq!(f.pending(), 0);
            for ((code, payload), (p, dir)) in got.iter().zip(&all) {
                let back = Packet::decode(*code, payload, *dir, version).unwrap();
                let want = if version == 1 { as_v1(p) } else { p.clone() };
                assert_eq!(back, want, "v{version}");
            }
        }
    }
}

#[test]
fn values_round_trip_through_a_recipe_and_a_wrong_size_is_refused() {
    let names: Vec<String> = [
        "timestamp",
        "actual_q",
        "robot_mode",
        "joint_mode",
        "elbow_position",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let types = answer(Side::Output, &names);
    let r = Recipe::from_reply(1, &names, &types).unwrap();
    let v = vec![
        Value::Double(1.5),
        Value::Vector6d([0.1, -0.2, 0.3, -0.4, 0.5, -0.6]),
        Value::Int32(7),
        Value::Vector6Int32([-1, 2, -3, 4, -5, 6]),
        Value::Vector3d([1.0, 2.0, 3.0]),
    ];
    let bytes = r.encode(&v).unwrap();
    assert_eq!(bytes.len(), 8 + 48 + 4 + 24 + 24);
    assert_eq!(r.decode(&bytes).unwrap(), v);
    assert!(r.decode(&bytes[..bytes.len() - 1]).is_err());
    // NOT_FOUND names the variable.
    let bad = vec!["actual_q".to_string(), "no_such_thing".to_string()];
    let e = Recipe::from_reply(1, &bad, &answer(Side::Output, &bad))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no_such_thing") && e.contains("NOT_FOUND"),
        "{e}"
    );
    assert_eq!(output_kind("output_double_register_47"), Some(Kind::Double));
    assert_eq!(output_kind("output_double_register_48"), None);
    assert_eq!(output_kind("input_int_register_07"), None);
}

/// 10⁶ random, truncated, corrupted and oversized packets into the framer and both decoders
/// (each direction, each version) and the recipe decoder: errors, never a panic.
#[test]
fn a_million_random_packets_make_no_side_panic() {
    let mut rng = ChaCha8Rng::seed_from_u64(0xF022);
    let valid: Vec<Vec<u8>> = samples()
        .iter()
        .flat_map(|(p, _)| [p.encode(1).unwrap(), p.encode(2).unwrap()])
        .collect();
    let names: Vec<String> = ["timestamp", "actual_q", "joint_mode"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let recipe = Recipe::from_reply(1, &names, &answer(Side::Output, &names)).unwrap();
    let codes = b"VvMUOISPXZ\0\xff";
    let (mut frames, mut errors) = (0usize, 0usize);
    for i in 0..1_000_000u32 {
        let bytes: Vec<u8> = match i % 4 {
            // Pure noise.
            0 => (0..rng.random_range(0..64)).map(|_| rng.random()).collect(),
            // A valid packet truncated or with flipped bytes.
            1 => {
                let mut b = valid[rng.random_range(0..valid.len())].clone();
                let n = rng.random_range(0..b.len() + 1);
                b.truncate(n);
                if !b.is_empty() && rng.random_bool(0.5) {
                    let k = rng.random_range(0..b.len());
                    b[k] = rng.random();
                }
                b
            }
            // A plausible header with a random type and payload.
            2 => {
                let n = rng.random_range(0..40usize);
                let mut b = vec![0, 0, codes[rng.random_range(0..codes.len())]];
                b.extend((0..n).map(|_| rng.random::<u8>()));
                let size = (b.len() as u16).to_be_bytes();
                b[0] = size[0];
                b[1] = size[1];
                b
            }
            // Oversized or undersized size fields.
            _ => {
                let size: u16 = if rng.random_bool(0.5) {
                    rng.random_range(MAX_PACKET as u16 + 1..=u16::MAX)
                } else {
                    rng.random_range(0..3)
                };
                let s = size.to_be_bytes();
                vec![s[0], s[1], b'U', 1, 2]
            }
        };
        // Each input is its own stream (noise ahead of a packet would desynchronise the rest).
        let mut f = Framer::new();
        f.push(&bytes);
        loop {
            match f.next_frame() {
                Ok(Some((code, payload))) => {
                    frames += 1;
                    for dir in [Direction::ToClient, Direction::ToController] {
                        for v in [1, 2] {
                            if let Ok(Packet::Data { payload, .. }) =
                                Packet::decode(code, &payload, dir, v)
                            {
                                let _ = recipe.decode(&payload);
                            }
                        }
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    // A broken stream cannot be resynchronised: a peer would be dropped.
                    errors += 1;
                    break;
                }
            }
        }
    }
    assert!(
        frames > 250_000 && errors > 100_000,
        "{frames} frames, {errors} errors"
    );
}

/// A controller whose outputs are a counter and whose inputs are kept.
#[derive(Default)]
struct Fake {
    t: Mutex<f64>,
    inputs: Mutex<Vec<(String, Value)>>,
}

impl Controller for Fake {
    fn outputs(&self, names: &[String], kinds: &[Kind], out: &mut Vec<Value>) {
        let mut t = self.t.lock().unwrap();
        *t += 0.002;
        for (n, k) in names.iter().zip(kinds) {
            out.push(match n.as_str() {
                "timestamp" => Value::Double(*t),
                "actual_q" => Value::Vector6d([*t; 6]),
                _ => Value::zero(*k),
            });
        }
    }
    fn input(&self, name: &str, value: Value) {
        self.inputs.lock().unwrap().push((name.to_string(), value));
    }
}

fn serve(max_version: u16) -> (RtdeServer, Arc<Fake>, Arc<Mutex<Vec<String>>>) {
    let fake = Arc::new(Fake::default());
    let log = Arc::new(Mutex::new(vec![]));
    let l2 = log.clone();
    let cfg = ServerConfig {
        max_version,
        log: Arc::new(move |s| l2.lock().unwrap().push(s)),
        ..ServerConfig::default()
    };
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let s = RtdeServer::start(listener, fake.clone(), cfg).unwrap();
    (s, fake, log)
}

const T: Duration = Duration::from_secs(2);

#[test]
fn client_and_server_agree_on_loopback() {
    let (server, fake, _) = serve(2);
    let mut c = RtdeClient::connect(server.local_addr(), T).unwrap();
    assert_eq!(c.negotiate().unwrap(), 2);
    assert_eq!(c.controller_version().unwrap()[0], 5);
    // An unknown output is refused by name.
    let e = c
        .setup_outputs(&["timestamp", "warp_drive"], 500.0)
        .unwrap_err();
    assert!(e.to_string().contains("warp_drive"), "{e}");
    c.setup_outputs(&["timestamp", "actual_q"], 500.0).unwrap();
    let inputs = c
        .setup_inputs(&["input_double_register_0", "input_int_register_0"])
        .unwrap();
    // A second client cannot take the same inputs.
    let mut c2 = RtdeClient::connect(server.local_addr(), T).unwrap();
    c2.negotiate().unwrap();
    let e = c2.setup_inputs(&["input_int_register_0"]).unwrap_err();
    assert!(e.to_string().contains("IN_USE"), "{e}");
    c.start().unwrap();
    let t0 = Instant::now();
    let mut stamps = vec![];
    while t0.elapsed() < Duration::from_millis(300) {
        let f = c.recv_newest(T).unwrap();
        stamps.push(f.values[0].as_f64().unwrap());
    }
    assert!(
        stamps.windows(2).all(|w| w[1] > w[0]),
        "timestamps increase"
    );
    let rate = *fake.t.lock().unwrap() / 0.002 / t0.elapsed().as_secs_f64();
    assert!(
        rate > 250.0 && rate < 700.0,
        "{rate:.0} packages/s at 500 Hz"
    );
    c.send_inputs(&inputs, &[Value::Double(0.25), Value::Int32(9)])
        .unwrap();
    let deadline = Instant::now() + T;
    while fake.inputs.lock().unwrap().len() < 2 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    let got = fake.inputs.lock().unwrap().clone();
    assert!(got.contains(&("input_double_register_0".into(), Value::Double(0.25))));
    assert!(got.contains(&("input_int_register_0".into(), Value::Int32(9))));
    c.pause().unwrap();
    c.close();
}

#[test]
fn a_client_falls_back_to_protocol_one_where_two_is_refused() {
    let (server, _, _) = serve(1);
    let mut c = RtdeClient::connect(server.local_addr(), T).unwrap();
    assert_eq!(c.negotiate().unwrap(), 1);
    c.setup_outputs(&["timestamp", "actual_q"], 125.0).unwrap();
    c.start().unwrap();
    let f = c.recv_newest(T).unwrap();
    assert!(f.values[0].as_f64().unwrap() > 0.0);
    assert!(f.values[1].as_vec6().is_some());
}

#[test]
fn a_peer_sending_garbage_is_dropped_with_a_reason_and_others_keep_streaming() {
    use std::io::{Read, Write};
    let (server, _, log) = serve(2);
    let mut good = RtdeClient::connect(server.local_addr(), T).unwrap();
    good.negotiate().unwrap();
    good.setup_outputs(&["timestamp"], 500.0).unwrap();
    good.start().unwrap();
    let mut bad = std::net::TcpStream::connect(server.local_addr()).unwrap();
    bad.set_read_timeout(Some(T)).unwrap();
    bad.write_all(&[0xff, 0xff, b'U', 1, 2, 3]).unwrap();
    let mut buf = [0u8; 64];
    let t0 = Instant::now();
    let n = bad.read(&mut buf).unwrap_or(0);
    assert_eq!(n, 0, "the server closes a garbage peer");
    assert!(t0.elapsed() < T);
    let deadline = Instant::now() + T;
    while !log.lock().unwrap().iter().any(|l| l.contains("bad stream")) {
        assert!(Instant::now() < deadline, "{:?}", log.lock().unwrap());
        std::thread::sleep(Duration::from_millis(5));
    }
    // A known type with a broken payload is refused as well.
    let mut bad2 = std::net::TcpStream::connect(server.local_addr()).unwrap();
    bad2.set_read_timeout(Some(T)).unwrap();
    bad2.write_all(&[0, 4, b'V', 2]).unwrap();
    assert_eq!(bad2.read(&mut buf).unwrap_or(0), 0);
    assert!(good.recv_newest(T).is_ok(), "the good client still streams");
}
