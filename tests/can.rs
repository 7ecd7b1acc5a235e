//! The CAN mapping against its DBC (parsed with the can-dbc crate), and the whole CAN path
//! over a real pseudo-tty: the simulated board behind an SLCAN adapter, bridged by `run
//! --slcan`, with a candump capture.

use gyrobridge::protocol::can::{CanEncoder, CanFrame, DEFAULT_BASE_ID, e2e_crc, offset};
use gyrobridge::protocol::{
    Ack, AckStatus, Command, Counts, GyroEstimate, Level, Message, ResultMsg, Sample, Status,
};
use std::collections::HashMap;
use std::process::{Command as Proc, Stdio};

mod common;
use common::wait_for;

fn dbc() -> can_dbc::Dbc {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/protocol/gyrobridge.dbc"
    ))
    .unwrap();
    can_dbc::Dbc::try_from(text.as_str()).expect("the DBC parses")
}

/// Every signal of `f` decoded the way the DBC says (little-endian, sign, factor, offset).
fn decode(dbc: &can_dbc::Dbc, f: &CanFrame) -> (String, HashMap<String, f64>) {
    let m = dbc
        .messages
        .iter()
        .find(|m| m.id == can_dbc::MessageId::Standard(f.id as u16))
        .unwrap_or_else(|| panic!("id {:#x} not in the DBC", f.id));
    assert_eq!(m.size, u64::from(f.len), "{}: DLC", m.name);
    let raw = u64::from_le_bytes(f.data);
    let bits = |s: &can_dbc::Signal| {
        assert_eq!(s.byte_order, can_dbc::ByteOrder::LittleEndian, "{}", s.name);
        let mask = if s.size == 64 {
            u64::MAX
        } else {
            (1 << s.size) - 1
        };
        (raw >> s.start_bit) & mask
    };
    // A multiplexed message: only the signals of the multiplexor's value.
    let mux = m
        .signals
        .iter()
        .find(|s| s.multiplexer_indicator == can_dbc::MultiplexIndicator::Multiplexor)
        .map(bits);
    let mut out = HashMap::new();
    for s in &m.signals {
        if let can_dbc::MultiplexIndicator::MultiplexedSignal(k) = s.multiplexer_indicator
            && Some(k) != mux
        {
            continue;
        }
        let float = dbc.extended_value_type_for_signal(m.id, &s.name)
            == Some(&can_dbc::SignalExtendedValueType::IEEEfloat32Bit);
        let v = if float {
            f64::from(f32::from_bits(bits(s) as u32))
        } else {
            let mut v = bits(s) as i64;
            if s.value_type == can_dbc::ValueType::Signed && v >= 1 << (s.size - 1) {
                v -= 1 << s.size;
            }
            v as f64
        };
        out.insert(s.name.clone(), v * s.factor + s.offset);
    }
    (m.name.clone(), out)
}

#[test]
fn the_dbc_matches_the_code_ids_lengths_and_scalings() {
    let dbc = dbc();
    let b = u32::from(DEFAULT_BASE_ID);
    let named = |name: &str| {
        dbc.messages
            .iter()
            .find(|m| m.name == name)
            .unwrap_or_else(|| panic!("{name} missing"))
            .id
    };
    let std = |off: u16| can_dbc::MessageId::Standard((b + u32::from(off)) as u16);
    assert_eq!(named("command"), std(offset::COMMAND));
    assert_eq!(named("ack"), std(offset::ACK));
    assert_eq!(named("sync"), std(offset::SYNC));
    assert_eq!(named("temperature"), std(offset::TEMPERATURE));
    assert_eq!(named("board_info"), std(offset::BOARD_INFO));
    assert_eq!(named("status"), std(offset::STATUS));
    assert_eq!(named("result"), std(offset::RESULT));
    assert_eq!(named("result_sigma"), std(offset::RESULT_SIGMA));
    for g in 0..16 {
        assert_eq!(named(&format!("data_{g}")), std(offset::DATA + g));
    }
    for i in 0..32 {
        assert_eq!(named(&format!("drift_{i}")), std(offset::DRIFT + i));
    }
    assert_eq!(dbc.messages.len(), 8 + 16 + 32);

    // Encode with the code, decode with the DBC.
    let mut enc = CanEncoder::new(DEFAULT_BASE_ID);
    let mut frames = Vec::new();
    let counts: Vec<i32> = (0..32).map(|i| 16_000_000 - 77_777 * i).collect();
    let s = Sample {
        tick: 0xDEAD_BEEF,
        counts: Counts::from_slice(&counts).unwrap(),
        temperature_centi_c: Some(-1234),
    };
    enc.encode(&Message::Sample(s), &mut frames);
    enc.encode(&Message::Sample(s), &mut frames);
    let r = ResultMsg {
        sample_seq: 1,
        fused_rate_dps: -123.456_79,
        fused_sigma_dps: 0.004_321,
        gyros: (0..32)
            .map(|i| GyroEstimate {
                drift_dps: 0.01 * i as f32 - 0.1,
                drift_sigma_dps: 0.000_5 * i as f32,
            })
            .collect(),
    };
    enc.encode(&Message::Result(r.clone()), &mut frames);
    enc.encode(&Message::Command(Command::SetRate { hz: 250 }), &mut frames);
    enc.encode(
        &Message::Ack(Ack {
            command_seq: 9,
            command: 3,
            status: AckStatus::Busy,
        }),
        &mut frames,
    );
    enc.encode(
        &Message::Status(Status {
            level: Level::Error,
            code: 4242,
            text: heapless::String::new(),
        }),
        &mut frames,
    );
    let info = gyrobridge::protocol::BoardInfo {
        serial: gyrobridge::protocol::bounded("DBC"),
        firmware: [1, 0, 0],
        sample_rate_hz: 1000,
        tick_rate_hz: 1_000_000,
        adc_bits: 24,
        polarity: gyrobridge::protocol::Polarity::Unipolar,
        has_temperature: true,
        vref_v: 5.0,
        channels: [gyrobridge::protocol::ChannelInfo {
            scale_factor_mv_per_dps: 4.3759,
            null_v: 2.5,
        }; 3]
            .into_iter()
            .collect(),
    };
    enc.encode(&Message::BoardInfo(info), &mut frames);
    let mut seen = std::collections::HashSet::new();
    let mut info_chunks = Vec::new();
    let mut info_fields = HashMap::new();
    for f in &frames {
        let (name, v) = decode(&dbc, f);
        seen.insert(name.clone());
        assert_eq!(
            v["crc8"],
            f64::from(e2e_crc(f.id as u16, &f.data)),
            "{name}: crc8"
        );
        let close = |key: &str, want: f64, tol: f64| {
            assert!(
                (v[key] - want).abs() <= tol,
                "{name}.{key}: {} vs {want}",
                v[key]
            )
        };
        match name.as_str() {
            "sync" => {
                assert!(v["seq"] == 0.0 || v["seq"] == 1.0);
                close("tick", f64::from(0xDEAD_BEEFu32), 0.0);
                close("n_minus_1", 31.0, 0.0);
                close("temperature_follows", 1.0, 0.0);
            }
            "temperature" => close("temperature", -12.34, 1e-9),
            "result" => {
                close("seq", 1.0, 0.0);
                close("fused_rate", f64::from(r.fused_rate_dps), 1e-6);
            }
            "result_sigma" => close("fused_sigma", f64::from(r.fused_sigma_dps), 1e-6),
            "command" => {
                close("command", 3.0, 0.0);
                close("arg", 250.0, 0.0);
            }
            "ack" => {
                close("counter", 9.0, 0.0);
                close("status", 3.0, 0.0);
            }
            "status" => {
                close("level", 2.0, 0.0);
                close("code", 4242.0, 0.0);
            }
            "board_info" => {
                // Multiplexed on its index: each chunk shows the fields it holds.
                info_chunks.push(v["index"] as u64);
                for (k, want) in v.iter().filter(|(k, _)| *k != "index" && *k != "crc8") {
                    info_fields.insert(k.clone(), *want);
                }
            }
            n if n.starts_with("data_") => {
                let g: usize = n[5..].parse().unwrap();
                close(&format!("ch{}", 2 * g), f64::from(counts[2 * g]), 0.0);
                close(
                    &format!("ch{}", 2 * g + 1),
                    f64::from(counts[2 * g + 1]),
                    0.0,
                );
            }
            n if n.starts_with("drift_") => {
                let i: usize = n[6..].parse().unwrap();
                close("drift", f64::from(r.gyros[i].drift_dps), 2e-6);
                close("drift_sigma", f64::from(r.gyros[i].drift_sigma_dps), 2e-6);
            }
            other => panic!("unexpected {other}"),
        }
    }
    assert_eq!(
        info_chunks,
        (0..10).collect::<Vec<u64>>(),
        "36 + 24 bytes in 6-byte chunks"
    );
    // The board's fields as a DBC decoder shows them; a float split across two chunks
    // from its halves, as the DBC's comment says.
    let field = |k: &str| info_fields[k];
    let split = |k: &str| {
        let bits = field(&format!("{k}_lo16")) as u32 | (field(&format!("{k}_hi16")) as u32) << 16;
        f64::from(f32::from_bits(bits))
    };
    let serial: Vec<u8> = (0..3)
        .map(|i| field(&format!("serial_char_{i}")) as u8)
        .collect();
    assert_eq!(serial, b"DBC");
    assert_eq!(field("serial_char_3"), 0.0);
    assert_eq!(field("n_gyros"), 3.0);
    assert_eq!(field("sample_rate_hz"), 1000.0);
    assert_eq!(field("tick_rate_hz"), 1e6);
    assert_eq!(field("adc_bits"), 24.0);
    assert_eq!(field("flags"), 1.0);
    assert_eq!(field("vref_v"), 5.0);
    let sf = f64::from(4.3759f32);
    assert_eq!(field("scale_factor_mv_per_dps_0"), sf);
    assert_eq!(field("scale_factor_mv_per_dps_1"), sf);
    assert_eq!(split("scale_factor_mv_per_dps_2"), sf);
    assert_eq!(split("null_v_0"), 2.5);
    assert_eq!(field("null_v_1"), 2.5);
    assert_eq!(field("null_v_2"), 2.5);
    // The value tables name the codes.
    let names = |msg: u32, sig: &str| -> Vec<(i64, String)> {
        dbc.value_descriptions_for_signal(can_dbc::MessageId::Standard((b + msg) as u16), sig)
            .unwrap_or_else(|| panic!("no value table for {sig}"))
            .iter()
            .map(|d| (d.id, d.description.clone()))
            .collect()
    };
    assert!(names(1, "status").contains(&(3, "busy".into())));
    assert!(names(0, "command").contains(&(4, "request_info".into())));
    assert!(names(5, "code").contains(&(1, "power_up".into())));
    assert_eq!(seen.len(), 8 + 16 + 32, "every message was exercised");
}

#[test]
fn sim_slcan_and_run_slcan_over_a_pty_with_a_candump_capture() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("slcan0");
    let cap = dir.path().join("cap.log");
    let bin = env!("CARGO_BIN_EXE_gyrobridge");
    let sim = Proc::new(bin)
        .args([
            "sim",
            "slcan",
            "--rate",
            "500",
            "--seed",
            "3",
            "--once",
            "--json-stats",
            "--link",
        ])
        .arg(&link)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for(&link);
    let out = Proc::new(bin)
        .args(["run", "--slcan"])
        .arg(&link)
        .args([
            "--can-bitrate",
            "1000000",
            "--seconds",
            "2",
            "--out",
            "jsonl",
            "--raw",
            "--json-stats",
            "--quiet",
            "--candump",
        ])
        .arg(&cap)
        .output()
        .unwrap();
    common::assert_ok(&out);
    let sim_out = sim.wait_with_output().unwrap();
    let stats: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stderr).lines().last().unwrap()).unwrap();
    let samples = stats["samples"].as_u64().unwrap();
    assert!(
        (990..=1010).contains(&samples),
        "{samples} samples in 2 s at 500 Hz"
    );
    // 500 Hz with results fits 1 Mbit/s (607 kbit/s at worst): no bus-load warning.
    assert!(!String::from_utf8_lossy(&out.stderr).contains("frames will be lost"));
    for k in [
        "crc_errors",
        "seq_gaps",
        "framing_errors",
        "samples_incomplete",
    ] {
        assert_eq!(stats[k], 0, "{k}");
    }
    let sim_stats: serde_json::Value = serde_json::from_str(
        String::from_utf8_lossy(&sim_out.stderr)
            .lines()
            .last()
            .unwrap(),
    )
    .unwrap();
    assert_eq!(sim_stats["samples_sent"].as_u64(), Some(samples));
    assert_eq!(sim_stats["results_received"].as_u64(), Some(samples));
    // The capture: candump -L lines; the sample frames carry what the bridge printed.
    let lines: Vec<String> = std::fs::read_to_string(&cap)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    let printed: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(printed.len() as u64, samples);
    let mut data_0 = HashMap::new();
    for l in &lines {
        let (ts, rest) = l.split_once(") ").expect("(time) iface id#data");
        let (secs, frac) = ts.trim_start_matches('(').split_once('.').unwrap();
        assert!(
            secs.parse::<u64>().unwrap() > 1_600_000_000 && frac.len() == 6,
            "{l}"
        );
        let (iface, frame) = rest.split_once(' ').unwrap();
        assert_eq!(iface, "slcan0");
        // The direction, as candump -x marks it: T for what the bridge sent (commands,
        // results: offsets 0x00 and 0x20..0x3F), R for what the board sent.
        let (frame, dir) = frame.split_once(' ').expect("id#data R|T");
        let (id, data) = frame.split_once('#').unwrap();
        let offset = u32::from_str_radix(id, 16).unwrap() - 0x100;
        let sent = offset == 0 || (0x20..0x40).contains(&offset);
        assert_eq!(dir, if sent { "T" } else { "R" }, "{l}");
        assert!(id.len() == 3 && data.len() % 2 == 0, "{l}");
        assert_eq!(data, data.to_uppercase());
        if id == "110" {
            let b: Vec<u8> = (0..8)
                .map(|i| u8::from_str_radix(&data[2 * i..2 * i + 2], 16).unwrap())
                .collect();
            let ch0 = i64::from(b[1]) | i64::from(b[2]) << 8 | i64::from(b[3]) << 16;
            data_0.insert(b[0], ch0);
        }
    }
    let last = printed.last().unwrap();
    let seq = last["seq"].as_u64().unwrap();
    assert_eq!(
        data_0.get(&(seq as u8)).copied(),
        last["counts"][0].as_i64(),
        "the capture holds the counts the bridge printed"
    );
    // The capture replays (issue 15): `replay cap.log` decodes the board's frames (R) to
    // the very samples the bridge printed live, and `replay --serve slcan cap.log` plays
    // them back as a board, as canplayer would, to a bridge that prints them again.
    let counts = |text: &str| -> Vec<serde_json::Value> {
        text.lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["counts"].clone())
            .collect()
    };
    let live = counts(&String::from_utf8_lossy(&out.stdout));
    let replayed = Proc::new(bin)
        .arg("replay")
        .arg(&cap)
        .arg("--raw")
        .output()
        .unwrap();
    common::assert_ok(&replayed);
    let r: Vec<serde_json::Value> = String::from_utf8_lossy(&replayed.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(r.len(), printed.len());
    for (a, b) in r.iter().zip(&printed) {
        for k in ["seq", "counts", "rate_dps", "board_time_ns"] {
            assert_eq!(a[k], b[k], "{k}");
        }
    }
    let link2 = dir.path().join("played");
    let board = Proc::new(bin)
        .args(["replay", "--serve", "slcan", "--once", "--link"])
        .arg(&link2)
        .arg(&cap)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for(&link2);
    let again = Proc::new(bin)
        .args(["run", "--slcan"])
        .arg(&link2)
        .args([
            "--can-bitrate",
            "1000000",
            "--seconds",
            "3",
            "--raw",
            "--quiet",
        ])
        .output()
        .unwrap();
    common::assert_ok(&again);
    common::assert_ok(&board.wait_with_output().unwrap());
    assert_eq!(counts(&String::from_utf8_lossy(&again.stdout)), live);
}

/// CAN faults through an SLCAN adapter: garbage on the serial line, a duplicated sample, a
/// reordered one, a bus-off (error frames from the adapter, 0.2 s of frames lost, a
/// restart), a board reset and a stuck gyro: every sample accounted for, the reset's time
/// mapping restarted, the gyro isolated and taken back.
#[test]
fn can_faults_over_slcan_are_counted_and_survived() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("slcan0");
    let bin = env!("CARGO_BIN_EXE_gyrobridge");
    let mut args = vec!["sim", "slcan", "--gyros", "4", "--seed", "6", "--once"];
    args.extend(["--json-stats", "--drop", "2e-4"]);
    for f in [
        "garbage@1",
        "duplicate@1.5",
        "reorder@2",
        "bus-off@2.5+0.2",
        "reset@3.5",
        "stuck@5+1:1",
    ] {
        args.extend(["--fault", f]);
    }
    let sim = Proc::new(bin)
        .args(&args)
        .arg("--link")
        .arg(&link)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for(&link);
    let out = Proc::new(bin)
        .args(["run", "--quiet", "--json-stats", "--seconds", "7.5"])
        // 4 gyros at 1 kHz with temperature take 490 kbit/s of the simulated bus; results
        // for every sample would add 740 more, past 1 Mbit/s: results at 100 Hz.
        .args(["--can-bitrate", "1000000", "--send-results", "100"])
        .args(["--out", "jsonl", "--slcan"])
        .arg(&link)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let s: serde_json::Value = serde_json::from_str(err.lines().last().unwrap()).unwrap();
    let sim_err = String::from_utf8_lossy(&sim.wait_with_output().unwrap().stderr).to_string();
    let sim_stats: serde_json::Value =
        serde_json::from_str(sim_err.lines().last().unwrap()).unwrap();
    // On CAN only samples are numbered: received + counted lost = sent.
    assert_eq!(
        s["samples"].as_u64().unwrap() + s["frames_lost"].as_u64().unwrap(),
        sim_stats["samples_sent"].as_u64().unwrap(),
        "{s}\n{sim_stats}"
    );
    assert_eq!(
        (s["bus_off"].as_u64(), s["bus_restarts"].as_u64()),
        (Some(1), Some(1))
    );
    assert!(
        s["frames_lost"].as_u64().unwrap() >= 150,
        "0.2 s bus-off: {s}"
    );
    assert_eq!(
        (s["duplicates"].as_u64(), s["reordered"].as_u64()),
        (Some(1), Some(1))
    );
    assert_eq!(s["seq_resets"], 1, "{s}");
    assert!(
        s["framing_errors"].as_u64().unwrap() >= 1,
        "garbage lines: {s}"
    );
    assert_eq!(
        (
            s["gyro_isolations"].as_u64(),
            s["gyro_readmissions"].as_u64()
        ),
        (Some(1), Some(1)),
        "{s}"
    );
    assert!(err.contains("board reset"), "{err}");
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let in_order: Vec<u64> = lines
        .iter()
        .filter(|l| l["late"] != true)
        .map(|l| l["board_time_ns"].as_u64().unwrap())
        .collect();
    assert!(
        in_order.windows(2).all(|w| w[1] > w[0]),
        "board time always forward"
    );
    assert_eq!(lines.iter().filter(|l| l["late"] == true).count(), 1);
}

#[test]
fn a_bus_too_slow_for_the_boards_frames_is_warned_of() {
    // The defaults: 3 gyros at 1 kHz with temperature, a result for every sample, on the
    // default 500 kbit/s: 999 - 1215 kbit/s needed (SPEC section 7).
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("slcan0");
    let bin = env!("CARGO_BIN_EXE_gyrobridge");
    let sim = Proc::new(bin)
        .args(["sim", "slcan", "--once", "--json-stats", "--link"])
        .arg(&link)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for(&link);
    let out = Proc::new(bin)
        .args(["run", "--slcan"])
        .arg(&link)
        .args(["--seconds", "2", "--json-stats", "--output", "/dev/null"])
        .output()
        .unwrap();
    common::assert_ok(&out);
    let sim = sim.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    // The simulated bus carries what 500 kbit/s carries (issue 15): the board's transmit
    // queue overruns, every sample it took is numbered, and the bridge counts the lost ones.
    let stats: serde_json::Value = serde_json::from_str(err.lines().last().unwrap()).unwrap();
    let sim_stats: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&sim.stderr).lines().last().unwrap()).unwrap();
    let (got, lost) = (
        stats["samples"].as_u64().unwrap(),
        stats["frames_lost"].as_u64().unwrap(),
    );
    let sent = sim_stats["samples_sent"].as_u64().unwrap();
    assert!(
        sim_stats["tx_overruns"].as_u64().unwrap() > 0,
        "{sim_stats}"
    );
    assert!(
        (sent - 20..=sent).contains(&(got + lost)),
        "{got} received + {lost} lost of {sent} taken"
    );
    // Per delivered sample: 4 board frames and 5 result frames of about 123 bits: some
    // 450 samples a second fit 500 kbit/s, not the 1000 the board takes.
    assert!(
        (600..1300).contains(&got) && lost > 600,
        "{got} of {sent} samples over 2 s"
    );
    assert!(
        err.contains("need 999 - 1215 kbit/s of CAN")
            && err.contains("200 - 243 % of the 500 kbit/s bus")
            && err.contains("--send-results"),
        "{err}"
    );
}
