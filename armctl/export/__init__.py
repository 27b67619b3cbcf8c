"""``armctl export``: a run log's topics as tables in Parquet, MATLAB .mat or CSV files.

- :mod:`.names` table and column names (valid MATLAB identifiers) and run names;
- :mod:`.flatten` structured arrays and decoded JSON messages into named 1-D columns;
- :mod:`.tables` one log's tables (per-sample topics through ``Log.columns``, JSON topics,
  the protocol steps with their end times), cut to a time window;
- :mod:`.meta` what goes with every export (the run's metadata, the source's sha256);
- :mod:`.parquet_out`, :mod:`.mat_out`, :mod:`.csv_out` one writer per format;
- :mod:`.job` the whole export: the sources, every output checked before any work, writing.

pyarrow (Parquet) and scipy (.mat) are imported only by their writers.
"""
