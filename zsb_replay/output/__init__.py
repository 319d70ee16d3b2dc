"""Output writers: the Parquet contract."""
