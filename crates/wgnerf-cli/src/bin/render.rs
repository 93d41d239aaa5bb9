use clap::Parser;

fn main() -> std::process::ExitCode {
    wgnerf_cli::exit(wgnerf_cli::render::run(wgnerf_cli::render::RenderArgs::parse()))
}
