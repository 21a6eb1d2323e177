"""What every layer of hrcd may use, and which needs only the standard library: files
written whole and read bounded (``files``), memory, cores and the ranges of settings
(``limits``), numbers as people read them (``numbers``), the algorithm table
(``algorithms``), named training settings (``recipes``) and the version."""
