"""Performance harness: ``python -m benchmarks`` runs the whole suite (``benchmarks/RESULTS.md``);
each section also runs alone (``python -m benchmarks.collect`` …). Every figure is printed with its
baseline measured in the same run: absolute figures on shared machines swing by tens of percent."""
