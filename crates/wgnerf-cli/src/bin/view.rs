fn main() -> std::process::ExitCode {
    wgnerf_cli::exit(wgnerf_cli::view::run(wgnerf_cli::parse::<wgnerf_cli::view::ViewArgs>()))
}
