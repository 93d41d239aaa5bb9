fn main() -> std::process::ExitCode {
    wgnerf_cli::exit(wgnerf_cli::render::run(wgnerf_cli::parse::<wgnerf_cli::render::RenderArgs>()))
}
