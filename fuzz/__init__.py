"""In-repo fuzzing of mojito's input handling: a mutation engine, and a runner that executes batches of
inputs in subprocesses so that a crash (signal), a hang or an unexpected exception is caught and the input
saved. See fuzz/README.md for the target API."""
