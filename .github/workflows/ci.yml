# Build, test, and upload the demo recording (.rrd) as an artifact.
name: ci
on: [push, pull_request]
jobs:
  test:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: dtolnay/rust-toolchain@master
        with:
          toolchain: "1.95"
          components: clippy, rustfmt
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      # The tests read real sample data from ../shared/data: fetched from its public sources
      # (evo, Kimera-VIO, OpenVINS, tsdf-fusion-python, KITTI) and checked file by file against
      # tests/test-data.sha256.
      - run: python3 scripts/fetch_test_data.py --dest ../shared/data
      - run: cargo fmt --check
      - run: cargo clippy --all-targets --release -- -D warnings
      # .ci/run calls .ci/test (installs the Vulkan driver and Python packages, runs every
      # test), then writes and verifies the recordings.
      - run: .ci/run
      - uses: actions/upload-artifact@v4
        with:
          name: recordings
          path: |
            recordings/*.rrd
            recordings/*.metrics.json
