"""`landsite`: main.py builds the parser from one thin module per subcommand (bench_<target>.py per bench target);
each parses its arguments, calls the room that does the work and prints what comes back.
May import every room; no room imports it."""
