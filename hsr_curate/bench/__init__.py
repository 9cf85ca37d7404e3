"""The paper's experiment: every method × target × seed, end to end, with a Table-I-style report."""
