use clap::Parser;

fn main() -> std::process::ExitCode {
    wgnerf_cli::exit(wgnerf_cli::export::run(wgnerf_cli::export::ExportArgs::parse()))
}
