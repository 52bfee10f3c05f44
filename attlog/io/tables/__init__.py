"""CSV and Parquet tables (docs/formats.md, docs/output.md), one module per job:

* ``source``: bytes in (a path or stdin, gzip with a limit on its expansion, the leading
  ``# key: value`` lines before the header);
* ``mapping``: how a log's columns map to attlog's quantities (ColumnMapping, the unit factors);
* ``header``: a header that names its columns and units in words, read as a ColumnMapping;
* ``reader``: CSV IMU logs in (read_csv_log), block by block, damaged rows counted; attitude
  tables read back (read_attitude_table);
* ``writers``: tables out (open_table: CSV, gzip CSV, Parquet or stdout, chunk by chunk and
  atomically; write_attitude_csv / _parquet) and an ImuLog as a default-schema CSV
  (write_log_csv).
"""
