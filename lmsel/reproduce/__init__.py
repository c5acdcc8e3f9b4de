"""``lmsel reproduce``: every simulated experiment of the paper's sec. 6 as one cached plan.

* :mod:`.plan` names the pieces (calibrations, training runs, compressions, evaluation
  blocks, decision logs) and which figure or claim reads them;
* :mod:`.pieces` computes one piece from its parameters and its inputs' files, nothing else;
* :mod:`.store` keeps finished pieces under a key of (kind, parameters, inputs, code);
* :mod:`.backends` runs pieces on local processes (loky) or a Dask cluster;
* :mod:`.scheduler` feeds the backend every piece whose inputs are done, and stores results;
* :mod:`.analysis`, :mod:`.figures` and :mod:`.report` turn stored pieces into results.json,
  PNG figures and report.md.
"""
