fn main() -> std::process::ExitCode {
    drivebench::cli::main()
}
