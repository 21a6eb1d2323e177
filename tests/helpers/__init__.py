"""What the tests share: the CLI run in-process (``command``), the independent enumerator
(``oracle``), real stations on 127.0.0.1 (``stations``), process-tree probes (``procs``),
the golden rows (``golden``, ``pair_golden``) and the fuzz harness (``fuzzing``, also a
script: ``python tests/helpers/fuzzing.py --cases 1500``)."""
