"""The `kaylion` command line and the user-facing files: scenarios, card and truth output, reports and plots."""
