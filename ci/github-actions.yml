# Example workflow: copy to .github/workflows/drivebench.yml in your
# firmware repository (where drivebench, its corpus and golden live).
name: drivebench
on: [push, pull_request]
jobs:
  gate:
    runs-on: ubuntu-latest
    strategy:
      matrix:
        shard: [1/2, 2/2]
    steps:
      - uses: actions/checkout@v4
      - uses: dtolnay/rust-toolchain@stable
      - uses: Swatinem/rust-cache@v2
      - name: drift gate
        run: ci/drivebench-gate.sh reports --budget --shard ${{ matrix.shard }}
      - name: publish reports
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: drivebench-reports-${{ strategy.job-index }}
          path: reports/
      - name: test summary
        if: always()
        uses: mikepenz/action-junit-report@v4
        with:
          report_paths: reports/drivebench-junit.xml
