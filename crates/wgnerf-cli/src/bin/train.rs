fn main() -> std::process::ExitCode {
    let args = wgnerf_cli::train::TrainArgs::from_env();
    wgnerf_cli::exit_with(wgnerf_cli::train::run(args).map(wgnerf_cli::train::Outcome::exit_code))
}
