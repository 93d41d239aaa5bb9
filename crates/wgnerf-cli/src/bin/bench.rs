fn main() -> std::process::ExitCode {
    wgnerf_cli::exit(wgnerf_cli::bench::run(wgnerf_cli::parse::<wgnerf_cli::bench::BenchArgs>()))
}
