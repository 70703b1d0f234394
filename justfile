# Recipes for working on rmap. Every one is a plain cargo call; the README never needs `just`.

# List the recipes
default:
    @just --list

# Format the workspace
fmt:
    cargo fmt --all

# Lint everything as CI does
clippy:
    cargo clippy --workspace --all-targets -- -D warnings

# Run every test (the README's test command)
test:
    cargo test --workspace

# Only the CLI tests
test-cli:
    cargo test --test cli

# Build the docs, warnings as errors
doc:
    RUSTDOCFLAGS='-D warnings' cargo doc --workspace --no-deps

# Run the benchmarks of one crate (e.g. `just bench rmap-map`)
bench crate:
    cargo bench -p {{crate}}

# The built-in default comparison (the README's main job)
compare *args:
    cargo run --release -- compare {{args}}

# Everything CI runs
ci:
    bash .ci/run

# rmap against OctoMap on the same scans, one process per run (e.g. `just vs-octomap ../shared/data/uos_3dtk 0.1 3`)
vs-octomap input="" res="0.1" rounds="3" structures="hash octree":
    bash benches/insert_vs_octomap.sh "{{input}}" "{{res}}" "{{rounds}}" "{{structures}}"
