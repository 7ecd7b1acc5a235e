//! gyrobridge binary: parse arguments, set up tracing, run, pick the exit code once.

use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = match gyrobridge::cli::parse_args() {
        Ok(cli) => cli,
        Err(e) => {
            eprintln!("gyrobridge: error: {e:#}");
            return ExitCode::from(2);
        }
    };
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    // One thread: every task here is I/O-bound and short, and a single-threaded runtime
    // answers a sample without handing it between threads (lower round-trip latency).
    let rt = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("gyrobridge: error: cannot start the runtime: {e}");
            return ExitCode::from(1);
        }
    };
    match rt.block_on(gyrobridge::cli::dispatch(cli)) {
        Ok(()) => ExitCode::SUCCESS,
        // A reader that closed our stdout (`| head`): the end, quietly, as other tools do.
        Err(e)
            if e.chain().any(|c| {
                c.downcast_ref::<std::io::Error>()
                    .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            }) =>
        {
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("gyrobridge: error: {e:#}");
            ExitCode::from(
                e.downcast_ref::<gyrobridge::cli::Exit>()
                    .map_or(1, |x| x.code),
            )
        }
    }
}
