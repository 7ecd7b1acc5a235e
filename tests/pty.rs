//! T1: the simulated board and the bridge over a real pseudo-tty, through the real
//! tokio-serial code path.

use gyrobridge::board::BoardFile;
use gyrobridge::estimate::EstimatorKind;
use gyrobridge::noise::NoiseModel;
use gyrobridge::pipeline::{CalibratedSample, Event, Output, RunOptions, RunStats, run};
use gyrobridge::sim::serve::{ServeOptions, serve_pty};
use gyrobridge::sim::{Preset, Profile, SimBoard, SimConfig};
use gyrobridge::transport::{pty::Pty, uart};
use std::path::Path;

#[derive(Default)]
struct Collect(Vec<CalibratedSample>);

impl Output for Collect {
    fn event(&mut self, ev: &Event<'_>) -> std::io::Result<()> {
        if let Event::Sample(s) = ev {
            self.0.push((*s).clone());
        }
        Ok(())
    }
}

fn config(preset: Preset, profile: Profile) -> SimConfig {
    let mut c = SimConfig::new(NoiseModel::uniform(3, preset.noise(1000.0)));
    c.profile = profile;
    c.record = true;
    c.seed = 11;
    c
}

/// The simulated board of `cfg` served on a pty, and the bridge's end of it: the link, the
/// board's stop and its task (which gives the board back).
type SimTask = tokio::task::JoinHandle<std::io::Result<SimBoard>>;

fn sim_link(
    cfg: SimConfig,
) -> (
    tokio_serial::SerialStream,
    tokio::sync::watch::Sender<bool>,
    SimTask,
) {
    let board = SimBoard::new(cfg).unwrap();
    let pty = Pty::open().unwrap();
    let path = pty.path().to_path_buf();
    let (stop, rx) = tokio::sync::watch::channel(false);
    let sim =
        tokio::spawn(async move { serve_pty(board, &pty, ServeOptions::default(), rx).await });
    let link = uart::open(&uart::UartSpec {
        path,
        baud: 921_600,
        line: Default::default(),
    })
    .unwrap()
    .0;
    (link, stop, sim)
}

async fn bridge(cfg: SimConfig, opts: RunOptions) -> (RunStats, Vec<CalibratedSample>, SimBoard) {
    let (link, stop, sim) = sim_link(cfg);
    let mut sink = Collect::default();
    let (_keep, shutdown) = tokio::sync::watch::channel(false);
    let stats = run(link, opts, &mut sink, shutdown).await;
    // The board reads what the bridge wrote last (the results of the last samples) before it
    // is stopped.
    tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    stop.send(true).unwrap();
    let board = sim.await.unwrap().unwrap();
    (stats, sink.0, board)
}

/// A run of `seconds` with the live estimator `kind` (MPU-6000-like noise per gyro).
fn estimated(kind: EstimatorKind, isolate: bool, seconds: f64) -> RunOptions {
    RunOptions {
        seconds: Some(seconds),
        estimator: Some(gyrobridge::pipeline::EstimatorConfig {
            kind,
            model: None,
            default_gyro: gyrobridge::noise::GyroNoise {
                arw_dpsh: 0.3,
                bias_instability_dph: 4.6,
                rrw_dphsh: 10.0,
                ..Default::default()
            },
            tuning: gyrobridge::estimate::Tuning::default(),
            isolate,
        }),
        ..RunOptions::default()
    }
}

fn secs(s: f64) -> RunOptions {
    RunOptions {
        seconds: Some(s),
        ..RunOptions::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn clean_link_delivers_every_sample_calibrated_against_the_truth() {
    let (stats, samples, board) =
        bridge(config(Preset::Mpu6000, Profile::Static(10.0)), secs(2.0)).await;
    assert_eq!(stats.error, None);
    let sent = board.stats();
    assert_eq!(
        stats.link.crc_errors + stats.link.seq_gaps + stats.link.resyncs,
        0
    );
    assert_eq!(
        stats.samples, sent.samples_sent,
        "every sample sent arrives"
    );
    assert!(
        (1960..=2040).contains(&samples.len()),
        "{} samples",
        samples.len()
    );
    // Counts arrive exactly as sent, and the calibrated means match the truth.
    let rec = board.recorded();
    let mut err_sum = [0.0f64; 3];
    let mut err_sq = [0.0f64; 3];
    for s in &samples {
        let r = rec.iter().find(|r| r.seq == s.seq).expect("sent");
        assert_eq!(r.counts, s.counts);
        for i in 0..3 {
            let e = s.rates_dps[i] - (r.true_rate_dps + r.bias_dps[i]);
            err_sum[i] += e;
            err_sq[i] += e * e;
        }
    }
    let n = samples.len() as f64;
    let sigma = 0.30 / 60.0 * 1000f64.sqrt(); // ARW per sample, deg/s
    for i in 0..3 {
        let mean = err_sum[i] / n;
        let sd = (err_sq[i] / n - mean * mean).sqrt();
        assert!(
            (sd / sigma - 1.0).abs() < 0.1,
            "gyro {i}: spread {sd} vs {sigma}"
        );
        assert!(
            mean.abs() < 4.0 * sigma / n.sqrt(),
            "gyro {i}: mean error {mean}"
        );
    }
    // Board time starts at 0, steps by 1 ms across the tick wrap (at 2 s) and maps to host time.
    assert_eq!(samples[0].board_time_ns, 0);
    for w in samples.windows(2) {
        assert_eq!(w[1].board_time_ns - w[0].board_time_ns, 1_000_000);
        assert_eq!(w[1].seq, w[0].seq + 1);
    }
    let last = samples.last().unwrap();
    assert!((last.rx_time_ns - last.host_time_ns).abs() < 50_000_000);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_frame_is_accounted_for_under_faults_and_none_corrupted_is_accepted() {
    let mut cfg = config(Preset::Mpu6000, Profile::parse("sine:50,2").unwrap());
    cfg.corrupt_per_byte = 2e-3;
    cfg.drop_per_frame = 2e-3;
    let (stats, samples, board) = bridge(cfg, secs(2.0)).await;
    let sent = board.stats();
    let l = &stats.link;
    assert!(
        sent.frames_corrupted > 20 && sent.frames_dropped > 0,
        "{sent:?}"
    );
    assert!(l.crc_errors + l.framing_errors > 0);
    assert_eq!(
        l.frames + l.frames_lost + u64::from(l.seq_first.unwrap()),
        sent.frames_sent,
        "received + lost = sent: {l:?} {sent:?}"
    );
    let rec = board.recorded();
    for s in &samples {
        let r = rec.iter().find(|r| r.seq == s.seq).expect("sent");
        assert!(
            !r.damaged,
            "seq {} was damaged on the wire but accepted",
            s.seq
        );
        assert_eq!(r.counts, s.counts);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn board_file_overrides_what_the_board_reports() {
    let text = "[[channel]]\nname = \"roll\"\nnull_v = 2.51\n\n[[channel]]\nsign = -1\n\n[[channel]]\nscale_factor_mv_per_dps = 8.7518\n";
    let file = BoardFile::parse(Path::new("board.toml"), text).unwrap();
    let opts = RunOptions {
        seconds: Some(1.0),
        board_file: Some(file),
        ..RunOptions::default()
    };
    let (stats, samples, board) = bridge(config(Preset::Ideal, Profile::Static(20.0)), opts).await;
    assert_eq!(stats.error, None);
    let mean =
        |i: usize| samples.iter().map(|s| s.rates_dps[i]).sum::<f64>() / samples.len() as f64;
    let null0 = board.config().null_v[0];
    // g0: null 2.51 V instead of the true null: 20 + (true - 2.51) / 4.3759 mV.
    let want0 = 20.0 + (null0 - 2.51) / 0.0043759;
    assert!((mean(0) - want0).abs() < 1e-3, "{} vs {want0}", mean(0));
    assert!((mean(1) + 20.0).abs() < 1e-3, "sign: {}", mean(1));
    assert!(
        (mean(2) - 10.0).abs() < 1e-3,
        "scale factor doubled: {}",
        mean(2)
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn board_file_with_the_wrong_channel_count_fails_naming_the_file() {
    let file = BoardFile::parse(Path::new("two.toml"), "[[channel]]\n[[channel]]\n").unwrap();
    let opts = RunOptions {
        seconds: Some(1.0),
        board_file: Some(file),
        ..RunOptions::default()
    };
    let (stats, samples, _) = bridge(config(Preset::Ideal, Profile::Static(0.0)), opts).await;
    let e = stats.error.expect("fails");
    assert!(e.starts_with("two.toml:1:") && e.contains("3 gyros"), "{e}");
    assert!(samples.is_empty());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_port_is_an_error_not_an_empty_success() {
    // A pty with nobody on the other end: the bridge asks, nobody answers.
    let pty = Pty::open().unwrap();
    let link = uart::open(&uart::UartSpec {
        path: pty.path().to_path_buf(),
        baud: 921_600,
        line: Default::default(),
    })
    .unwrap()
    .0;
    let mut sink = Collect::default();
    let (_keep, shutdown) = tokio::sync::watch::channel(false);
    let stats = run(link, secs(1.0), &mut sink, shutdown).await;
    let e = stats.error.expect("an error");
    assert!(e.contains("no board answered"), "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn results_go_back_to_the_board_for_every_sample() {
    let opts = estimated(EstimatorKind::Optimal, true, 1.0);
    let (stats, samples, board) = bridge(config(Preset::Mpu6000, Profile::Static(5.0)), opts).await;
    assert_eq!(stats.error, None);
    let sim = board.stats();
    assert_eq!(sim.results_received, samples.len() as u64);
    let rt = sim.round_trip_us.expect("round trips measured");
    assert_eq!(rt.count, samples.len());
    assert!(rt.p50 > 0.0 && rt.p50 <= rt.p99 && rt.p99 <= rt.max);
    // The fused rate follows the table rate.
    let tail = &samples[samples.len() / 2..];
    let fused: f64 = tail
        .iter()
        .map(|s| s.estimate.as_ref().unwrap().rate_dps)
        .sum::<f64>()
        / tail.len() as f64;
    assert!((fused - 5.0).abs() < 0.05, "fused {fused}");
}

/// A board that streams but never reads what the bridge sends back (issue 14, item 1): the
/// bridge neither hangs nor grows its write queue; the result frames it cannot send are
/// dropped and counted, every sample is still delivered, and the run ends on its deadline.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_board_that_stops_reading_neither_hangs_the_bridge_nor_costs_a_sample() {
    use gyrobridge::protocol::{
        BoardInfo, ChannelInfo, Counts, Encoder, Message, Polarity, Sample,
    };
    let n = 8;
    let pty = Pty::open().unwrap();
    let path = pty.path().to_path_buf();
    let (done_tx, mut done) = tokio::sync::watch::channel(false);
    let board = tokio::spawn(async move {
        let mut enc = Encoder::new();
        let mut out = Vec::new();
        enc.encode(
            &Message::BoardInfo(BoardInfo {
                serial: gyrobridge::protocol::bounded("DEAF"),
                firmware: [1, 0, 0],
                sample_rate_hz: 1000,
                tick_rate_hz: 1_000_000,
                adc_bits: 24,
                polarity: Polarity::Bipolar,
                has_temperature: false,
                vref_v: 2.5,
                channels: std::iter::repeat_n(
                    ChannelInfo {
                        scale_factor_mv_per_dps: 5.0,
                        null_v: 0.0,
                    },
                    n,
                )
                .collect(),
            }),
            &mut out,
        );
        let t0 = tokio::time::Instant::now();
        let mut sent = 0u32;
        // It writes samples at 1 kHz and never reads a byte.
        while !*done.borrow() {
            let due = (t0.elapsed().as_secs_f64() * 1000.0) as u32;
            while sent < due {
                let s = Sample {
                    tick: sent * 1000,
                    counts: Counts::from_slice(&vec![1000; n]).unwrap(),
                    temperature_centi_c: None,
                };
                enc.encode(&Message::Sample(s), &mut out);
                sent += 1;
            }
            tokio::select! {
                r = pty.writable(), if !out.is_empty() => {
                    r.unwrap();
                    match pty.try_write(&out) {
                        Ok(k) => drop(out.drain(..k)),
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                        Err(e) => panic!("{e}"),
                    }
                }
                _ = tokio::time::sleep(std::time::Duration::from_millis(2)) => {}
                _ = done.changed() => {}
            }
        }
        (sent, pty)
    });
    let link = uart::open(&uart::UartSpec {
        path,
        baud: 921_600,
        line: Default::default(),
    })
    .unwrap()
    .0;
    let opts = estimated(EstimatorKind::Mean, false, 4.0);
    let mut sink = Collect::default();
    let (_keep, shutdown) = tokio::sync::watch::channel(false);
    let t0 = std::time::Instant::now();
    let stats = tokio::time::timeout(
        std::time::Duration::from_secs(30),
        run(link, opts, &mut sink, shutdown),
    )
    .await
    .expect("the bridge hung on a board that does not read");
    let took = t0.elapsed().as_secs_f64();
    done_tx.send(true).unwrap();
    let (sent, _pty) = board.await.unwrap();
    // 4 s of streaming, the stop retried (5 x 0.3 s) and the link closed (at most 1 s), with
    // room for a loaded machine: the bound only says "no hang".
    assert!(took < 4.0 + 1.5 + 1.0 + 4.0, "the run took {took:.1} s");
    assert!(stats.results_dropped > 0, "{stats:?}");
    assert!(stats.samples > 3500, "{} of {sent} samples", stats.samples);
    assert_eq!(stats.samples as usize, sink.0.len());
    assert_eq!(stats.link.crc_errors, 0);
}

/// A board that answers wrongly: its frames written over and over to a pty for the run.
async fn misbehaving_board(frames: Vec<u8>, opts: RunOptions) -> RunStats {
    let pty = Pty::open().unwrap();
    let link = uart::open(&uart::UartSpec {
        path: pty.path().to_path_buf(),
        baud: 921_600,
        line: Default::default(),
    })
    .unwrap()
    .0;
    let board = tokio::spawn(async move {
        loop {
            let _ = pty.try_write(&frames);
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        }
    });
    let mut sink = Collect::default();
    let (_keep, shutdown) = tokio::sync::watch::channel(false);
    let stats = run(link, opts, &mut sink, shutdown).await;
    board.abort();
    stats
}

/// Without board info the run fails, and says why: the board info came but was refused
/// (a rate of 0 Hz), or the board streamed without ever sending one; not "no board answered".
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_run_without_board_info_says_which_way_it_failed() {
    use gyrobridge::protocol::{
        BoardInfo, ChannelInfo, Counts, Encoder, Message, Polarity, Sample,
    };
    let mut enc = Encoder::new();
    let mut bad_info = Vec::new();
    enc.encode(
        &Message::BoardInfo(BoardInfo {
            serial: gyrobridge::protocol::bounded("BAD"),
            firmware: [1, 0, 0],
            sample_rate_hz: 0,
            tick_rate_hz: 1_000_000,
            adc_bits: 24,
            polarity: Polarity::Bipolar,
            has_temperature: false,
            vref_v: 2.5,
            channels: [ChannelInfo {
                scale_factor_mv_per_dps: 5.0,
                null_v: 0.0,
            }; 3]
                .into_iter()
                .collect(),
        }),
        &mut bad_info,
    );
    let e = misbehaving_board(bad_info, secs(1.0))
        .await
        .error
        .expect("an error");
    assert!(
        e.contains("refused") && !e.contains("no board answered"),
        "{e}"
    );

    let mut samples = Vec::new();
    for k in 0..20 {
        enc.encode(
            &Message::Sample(Sample {
                tick: k * 1000,
                counts: Counts::from_slice(&[0; 3]).unwrap(),
                temperature_centi_c: None,
            }),
            &mut samples,
        );
    }
    let e = misbehaving_board(samples, secs(1.0))
        .await
        .error
        .expect("an error");
    assert!(
        e.contains("streams samples") && e.contains("never sent its board info"),
        "{e}"
    );
}

/// Requests from outside the run loop (what the Foxglove services send): board commands
/// answered with the board's acknowledgement, estimator requests by the bridge, and a stop
/// that ends the run and is answered once the board acknowledged it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn requests_from_outside_are_answered_with_the_boards_ack() {
    use gyrobridge::pipeline::control::{self, Request};
    let opts = estimated(EstimatorKind::Optimal, true, 30.0);
    let (link, stop, sim) = sim_link(config(Preset::Mpu6000, Profile::Static(5.0)));
    let (controller, calls) = control::channel();
    let asks = tokio::spawn(async move {
        tokio::time::sleep(std::time::Duration::from_millis(700)).await;
        let mut replies = Vec::new();
        for r in [
            Request::SetRate { hz: 500 },
            Request::ZeroRate { seconds: 0.2 },
            Request::ResetEstimator,
            Request::SetRate { hz: 1_000_000 },
            Request::Start,
        ] {
            replies.push((r, controller.call(r).await));
            tokio::time::sleep(std::time::Duration::from_millis(300)).await;
        }
        replies.push((Request::Stop, controller.call(Request::Stop).await));
        replies
    });
    let mut sink = Collect::default();
    let (_keep, shutdown) = tokio::sync::watch::channel(false);
    let t0 = std::time::Instant::now();
    let stats = gyrobridge::pipeline::Run::new(&opts, &mut sink)
        .with_control(calls)
        .live(link, None, shutdown)
        .await;
    stop.send(true).unwrap();
    sim.await.unwrap().unwrap();
    let replies = asks.await.unwrap();
    assert!(stats.error.is_none(), "{:?}", stats.error);
    assert!(t0.elapsed().as_secs_f64() < 10.0, "stop ended the run");
    let by = |i: usize| &replies[i].1;
    assert!(by(0).ok && by(0).ack == Some("ok"), "{:?}", by(0));
    assert!(by(1).ok && by(1).ack.is_none(), "{:?}", by(1));
    assert!(by(2).ok, "{:?}", by(2));
    assert!(
        !by(3).ok && by(3).ack == Some("bad argument"),
        "{:?}",
        by(3)
    );
    assert!(by(4).ok && by(4).ack == Some("ok"), "{:?}", by(4));
    assert!(by(5).ok && by(5).ack == Some("ok"), "{:?}", by(5));
    assert_eq!(stats.board_rate_hz, Some(500));
    // After the new rate: samples 2 ms apart on the board's clock, every one estimated.
    let tail = &sink.0[sink.0.len() - 200..];
    for w in tail.windows(2) {
        assert_eq!(w[1].board_time_ns - w[0].board_time_ns, 2_000_000);
    }
    assert_eq!(stats.link.frames_lost, 0);
}
