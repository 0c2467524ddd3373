"""Performance harness (never run as tests). Each module prints ratios against a baseline
measured in the same run: absolute figures on shared machines swing by tens of percent."""
