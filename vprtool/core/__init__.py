"""Pure numpy core: no file I/O, no printing, no imports from io/cli/report/sim/pipeline."""
