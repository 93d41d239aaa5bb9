use clap::Parser;

fn main() -> std::process::ExitCode {
    wgnerf_cli::exit(wgnerf_cli::train::run(wgnerf_cli::train::TrainArgs::parse()))
}
