"""One module per subcommand; each defines `register(app)`. Order here is the order in --help."""

COMMAND_MODULES = ["info", "sim", "extract", "segment", "slam", "batch", "eval", "view", "experiment", "train_encoder", "dump_config"]
