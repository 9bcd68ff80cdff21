use clap::{Parser, Subcommand};

mod cmd;

/// Regenerate, score and visualize 3D LiDAR anomaly segmentation benchmarks.
#[derive(Parser)]
#[command(name = "lidar-ood", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    Inspect(cmd::inspect::Args),
    Generate(cmd::generate::Args),
    Score(cmd::score::Args),
    Demo(cmd::demo::Args),
    Visualize(cmd::visualize::Args),
    Verify(cmd::verify::Args),
    Stats(cmd::stats::Args),
    Audit(cmd::audit::Args),
}

fn main() {
    // Rust ignores SIGPIPE, so printing into a closed pipe panics; a command-line tool should
    // just stop, as cat does.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of a signal, before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Inspect(a) => cmd::inspect::run(a),
        Command::Generate(a) => cmd::generate::run(a),
        Command::Score(a) => cmd::score::run(a),
        Command::Demo(a) => cmd::demo::run(a),
        Command::Visualize(a) => cmd::visualize::run(a),
        Command::Verify(a) => cmd::verify::run(a),
        Command::Stats(a) => cmd::stats::run(a),
        Command::Audit(a) => cmd::audit::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
