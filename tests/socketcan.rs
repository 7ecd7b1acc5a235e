//! Real SocketCAN: the simulated board on vcan0 read by the bridge, results back, error
//! frames, a bus restart. Needs kernel CAN (vcan): ignored here, run with `--ignored` where
//! vcan exists and in the VM of `tools/vm_can_test.sh` (which CI runs).

use gyrobridge::pipeline::{LinkFraming, RunOptions, run};
use gyrobridge::protocol::codec::CanBoard;
use gyrobridge::sim::serve::{ServeOptions, serve_stream};
use gyrobridge::sim::{Preset, Profile, SimBoard, SimConfig};
use gyrobridge::transport::socketcan;
use std::time::Duration;

const IFACE: &str = "vcan0";

fn board(rate_hz: u32) -> SimBoard {
    let mut cfg = SimConfig::new(gyrobridge::noise::NoiseModel::uniform(
        3,
        Preset::Mpu6000.noise(f64::from(rate_hz)),
    ));
    cfg.rate_hz = rate_hz;
    cfg.profile = Profile::Static(5.0);
    cfg.baud = 100_000_000;
    SimBoard::with_codec(cfg, Box::new(CanBoard::socketcan(0x100))).unwrap()
}

fn estimator() -> Option<gyrobridge::pipeline::EstimatorConfig> {
    Some(gyrobridge::pipeline::EstimatorConfig {
        kind: gyrobridge::estimate::EstimatorKind::Optimal,
        model: None,
        default_gyro: gyrobridge::noise::GyroNoise {
            arw_dpsh: 0.30,
            bias_instability_dph: 4.6,
            rrw_dphsh: 10.0,
            ..Default::default()
        },
        tuning: gyrobridge::estimate::Tuning::default(),
        isolate: true,
    })
}

/// Sends a controller error frame of `class` on the interface (vcan loops it back to every
/// socket that accepts error frames).
fn error_frame(class: u32) {
    use ::socketcan::{CanErrorFrame, CanFrame, CanSocket, Socket};
    let s = CanSocket::open(IFACE).unwrap();
    let f = CanErrorFrame::new_error(class, &[0; 8]).unwrap();
    s.write_frame(&CanFrame::Error(f)).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs SocketCAN (vcan): tools/vm_can_test.sh"]
async fn sim_on_vcan_read_by_run_with_results_back_error_frames_and_a_restart() {
    socketcan::ensure_vcan(IFACE).expect("vcan0");
    let (stop, stop_rx) = tokio::sync::watch::channel(false);
    let sim_stream = socketcan::open(IFACE).unwrap();
    let sim = tokio::spawn(serve_stream(
        board(1000),
        sim_stream,
        ServeOptions::default(),
        stop_rx,
    ));
    // Error frames in the middle of the run: a bus-off, then the controller's restart.
    let faults = tokio::spawn(async {
        tokio::time::sleep(Duration::from_millis(800)).await;
        error_frame(0x40);
        tokio::time::sleep(Duration::from_millis(100)).await;
        error_frame(0x100);
    });
    let link = socketcan::open(IFACE).unwrap();
    let opts = RunOptions {
        framing: LinkFraming::SocketCan { base: 0x100 },
        seconds: Some(2.0),
        estimator: estimator(),
        ..RunOptions::default()
    };
    let mut sink = Collect::default();
    let (_keep, shutdown) = tokio::sync::watch::channel(false);
    let stats = run(link, opts, &mut sink, shutdown).await;
    faults.await.unwrap();
    stop.send(true).unwrap();
    let board = sim.await.unwrap().unwrap();
    let s = board.stats();
    eprintln!("bridge: {stats:?}\nsim: {s:?}");
    assert_eq!(stats.error, None);
    // Under TCG the emulator's speed varies from run to run and machine to machine: a
    // stall overflows the CAN socket's buffer and frames are lost. What must hold exactly
    // is the accounting (every sample sent is received or counted lost), the loss bounded.
    assert!(
        (1800..=2020).contains(&stats.samples),
        "{} samples in 2 s at 1 kHz",
        stats.samples
    );
    assert_eq!(stats.link.crc_errors, 0);
    let seq_span = stats.link.seq_last.unwrap() - stats.link.seq_first.unwrap() + 1;
    assert_eq!(
        u64::from(seq_span),
        stats.samples + stats.link.frames_lost,
        "every sample in the numbered span received or counted lost"
    );
    assert!(
        (0..=20).contains(&(s.samples_sent - u64::from(seq_span))),
        "only the few in flight at the stop unaccounted: {} sent, {seq_span} seen",
        s.samples_sent
    );
    assert!(
        stats.link.frames_lost * 4 <= s.samples_sent,
        "loss at most 25 %: {} of {}",
        stats.link.frames_lost,
        s.samples_sent
    );
    assert!(
        s.results_received * 100 >= stats.samples * 95,
        "a result for (nearly) every sample: {} of {}",
        s.results_received,
        stats.samples
    );
    assert_eq!(stats.link.bus_errors, 2);
    assert_eq!(stats.link.bus_off, 1);
    assert_eq!(stats.link.bus_restarts, 1);
    assert_eq!(sink.0, stats.samples);
    // Receive times from the kernel, in order and on the wall clock.
    assert_eq!(stats.samples_kernel_timed, stats.samples);
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as i64;
    assert!(sink.1.windows(2).all(|w| w[0] <= w[1]));
    assert!(
        sink.1
            .iter()
            .all(|t| (now - t) > 0 && (now - t) < 10_000_000_000)
    );
}

/// Counts samples and keeps their receive times.
#[derive(Default)]
struct Collect(u64, Vec<i64>);

impl gyrobridge::pipeline::Output for Collect {
    fn event(&mut self, ev: &gyrobridge::pipeline::Event<'_>) -> std::io::Result<()> {
        if let gyrobridge::pipeline::Event::Sample(s) = ev {
            self.0 += 1;
            self.1.push(s.rx_time_ns);
        }
        Ok(())
    }
}
