"""Evaluation: the benchmarks' metric rules, query-set loaders, batch evaluation, ablation and speed bench."""
