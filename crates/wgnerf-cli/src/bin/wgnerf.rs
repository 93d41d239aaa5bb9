use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

/// The tool as one command with subcommands, as cargo and git are (`train` and `render` are
/// also binaries of their own).
#[derive(Parser, Debug)]
#[command(name = "wgnerf", version, about = "NeRFs trained and rendered with WGSL compute shaders (wgpu).")]
struct Wgnerf {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Train a NeRF on a dataset or the built-in scene.
    Train(Box<wgnerf_cli::train::TrainArgs>),
    /// Render novel views from a checkpoint.
    Render(wgnerf_cli::render::RenderArgs),
    /// Export what a checkpoint learnt (a mesh).
    Export(wgnerf_cli::export::ExportArgs),
    /// Make a dataset from a video or a folder of photos (ffmpeg, COLMAP).
    Prepare(wgnerf_cli::prepare::PrepareArgs),
    /// Benchmark the passes on an adapter.
    Bench(wgnerf_cli::bench::BenchArgs),
    /// Look around a checkpoint in a window.
    #[cfg(feature = "view")]
    View(wgnerf_cli::view::ViewArgs),
}

fn main() -> std::process::ExitCode {
    use wgnerf_cli::{bench, exit, exit_with, export, render, train};
    // `train --help` shows the library's defaults, as the train binary's does.
    let matches = wgnerf_cli::matches(Wgnerf::command().mut_subcommand("train", train::with_defaults));
    let parsed = Wgnerf::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    match parsed.command {
        Command::Train(args) => exit_with(train::run(*args).map(train::Outcome::exit_code)),
        Command::Render(args) => exit(render::run(args)),
        Command::Export(args) => exit(export::run(args)),
        Command::Bench(args) => exit(bench::run(args)),
        Command::Prepare(args) => exit(wgnerf_cli::prepare::run(args)),
        #[cfg(feature = "view")]
        Command::View(args) => exit(wgnerf_cli::view::run(args)),
    }
}
