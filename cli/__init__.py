"""The `ontime` command line and the offline tooling: everything `ontime serve` does not run."""
