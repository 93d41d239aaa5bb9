use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = wgnerf_cli::train::TrainArgs::parse();
    wgnerf_cli::exit_with(wgnerf_cli::train::run(args).map(wgnerf_cli::train::Outcome::exit_code))
}
