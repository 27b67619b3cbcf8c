"""``armctl runs``: a catalogue of a folder of run logs.

- :mod:`.fields` the documented fields of a run and how one log's row is read (summary and
  metadata only, never the messages);
- :mod:`.index` the sqlite3 index beside the logs, keyed by path, size and mtime, refreshed
  when stale;
- :mod:`.query` ``--where`` and ``--sort`` as SQL through SQLite, read-only, under an
  authorizer that allows reading the runs table and a few functions, nothing else.
"""
