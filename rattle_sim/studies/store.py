"""The result store of a study: one Parquet table, a CSV copy, and a journal while it runs.

An output folder holds:

* ``results.parquet``: one row per cell (pandas + pyarrow).  Nested record keys
  are flattened into columns (``engaged.pp_acceleration_m_s2``,
  ``inputs.clutch.hysteresis_kgfm[1]``); lists and mappings inside a column are
  JSON text; the ``record`` column holds each cell's whole record as JSON.
* ``results.csv``: the same table without the ``record`` column.
* ``journal.jsonl``: one JSON record per finished cell, appended and flushed
  as each cell finishes, so that a study killed at any moment loses no finished
  cell.  It is folded into the table (and removed) when the study ends.
* ``study.yaml``: the study file the results came from.

A cell is *done* when the store holds a record with its hash and no error;
``--resume`` reuses done cells and recomputes the rest (errored cells included).
"""

import json
import math
import os
from pathlib import Path
import time
from typing import Any, Dict, Iterable, List, Union

from rattle_sim.errors import ConfigError, OutputError

__all__ = ['CSV_FILE', 'JOURNAL_FILE', 'ResultStore', 'STUDY_FILE', 'TABLE_FILE',
           'flatten', 'to_frame']

TABLE_FILE = 'results.parquet'
CSV_FILE = 'results.csv'
JOURNAL_FILE = 'journal.jsonl'
STUDY_FILE = 'study.yaml'

#: Least time between two rewrites of the table while a study runs [s].
REWRITE_INTERVAL_S = 10.0

#: Columns first in the table, in this order (when present).
LEADING_COLUMNS = ('study', 'index', 'hash', 'scenario_hash', 'preset', 'condition', 'rpm',
                   'impact', 'error')


def _json_default(value: Any) -> Any:
    if hasattr(value, 'item'):
        return value.item()
    if hasattr(value, 'tolist'):
        return value.tolist()
    raise OutputError(f'not JSON serializable: {type(value).__name__}')


def dumps(record: dict) -> str:
    """Return ``record`` as one line of JSON (NaN and inf as null)."""
    return json.dumps(_finite(record), default=_json_default, separators=(',', ':'))


def _finite(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def flatten(record: dict, prefix: str = '') -> Dict[str, Any]:
    """Return ``record`` as flat columns: nested keys joined by ``.``, lists as JSON text.

    The values of ``inputs`` and ``scales`` are kept whole (an axis value may itself be a
    list or a mapping): ``inputs.clutch.negative_angles_deg`` holds the list as JSON.
    """
    flat = {}
    for key, value in record.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict) and prefix == '' and key in ('inputs', 'scales'):
            for path, v in value.items():
                flat[f'{name}.{path}'] = _cell_value(v)
        elif isinstance(value, dict):
            flat.update(flatten(value, f'{name}.'))
        else:
            flat[name] = _cell_value(value)
    return flat


def _cell_value(value: Any) -> Any:
    return dumps(value) if isinstance(value, (list, tuple, dict)) else value


def to_frame(records: Iterable[dict], *, with_record: bool = True):
    """Return a pandas DataFrame with one row per record (see the module's layout).

    :param records: cell records
    :param with_record: add the ``record`` column (the whole record as JSON)
    """
    import pandas as pd
    rows = []
    for record in records:
        row = flatten(record)
        if with_record:
            row['record'] = dumps(record)
        rows.append(row)
    frame = pd.DataFrame(rows)
    leading = [c for c in LEADING_COLUMNS if c in frame.columns]
    frame = frame[leading + [c for c in frame.columns if c not in leading]]
    for column in frame.columns:
        if frame[column].dtype == object:
            kinds = {type(v) for v in frame[column] if v is not None and v == v}
            if len(kinds) > 1:  # e.g. numbers and text in one input column: keep it as text
                frame[column] = [v if v is None or isinstance(v, str) else json.dumps(v)
                                 for v in frame[column]]
    if 'index' in frame.columns:
        frame = frame.sort_values('index', kind='stable').reset_index(drop=True)
    return frame


def _replace(path: Path, write) -> None:
    """Write ``path`` through a temporary file renamed into place (never a torn file)."""
    tmp = path.with_name(f'.{path.name}.tmp{os.getpid()}')
    write(tmp)
    os.replace(tmp, path)


class ResultStore:
    """The output folder of a study.

    :param out: output folder (created if missing)
    """

    def __init__(self, out: Union[str, Path]) -> None:
        self.out = Path(out)
        self.table_path = self.out / TABLE_FILE
        self.csv_path = self.out / CSV_FILE
        self.journal_path = self.out / JOURNAL_FILE
        self.records: Dict[int, dict] = {}
        self._journal = None
        self._written = 0.0

    def exists(self) -> bool:
        """Return True if the folder holds results (a table or a journal)."""
        return self.table_path.exists() or self.journal_path.exists()

    def load(self) -> List[dict]:
        """Return every stored record: the table's, then the journal's (later ones win).

        A torn last journal line (the process was killed while writing it) is skipped.
        """
        records = []
        if self.table_path.exists():
            import pandas as pd
            try:
                frame = pd.read_parquet(self.table_path, columns=['record'])
            except Exception as exc:  # noqa: B902 - pyarrow raises many types
                raise ConfigError(f'{self.table_path}: cannot read the stored results: '
                                  f'{exc}') from None
            records.extend(json.loads(text) for text in frame['record'])
        if self.journal_path.exists():
            for line in self.journal_path.read_text(encoding='utf-8').splitlines():
                try:
                    records.append(json.loads(line))
                except json.JSONDecodeError:
                    continue
        return records

    def done(self) -> Dict[str, dict]:
        """Return ``{hash: record}`` of the stored cells that finished without an error."""
        return {r['hash']: r for r in self.load() if r.get('hash') and not r.get('error')}

    def start(self, study_text: str) -> None:
        """Create the folder, write ``study.yaml`` and open the journal for appending."""
        self.out.mkdir(parents=True, exist_ok=True)
        if study_text:
            _replace(self.out / STUDY_FILE, lambda p: p.write_text(study_text, encoding='utf-8'))
        self._journal = open(self.journal_path, 'a', encoding='utf-8')
        self._written = time.monotonic()

    def add(self, record: dict, *, journal: bool = True) -> None:
        """Add one cell's record; journal it at once, and rewrite the table now and then.

        :param record: the cell's record (``index`` identifies the cell); NaN and inf are
            kept as None, as JSON has them
        :param journal: append it to the journal (False for records reused from the store)
        """
        record = _finite(record)
        self.records[record['index']] = record
        if journal and self._journal is not None:
            self._journal.write(dumps(record) + '\n')
            self._journal.flush()
        if time.monotonic() - self._written >= REWRITE_INTERVAL_S:
            self.write()

    def write(self) -> None:
        """Rewrite the table and the CSV from the records so far (atomically)."""
        self._written = time.monotonic()
        if not self.records:
            return
        records = [self.records[i] for i in sorted(self.records)]
        frame = to_frame(records)
        _replace(self.table_path, lambda p: frame.to_parquet(p, engine='pyarrow', index=False))
        _replace(self.csv_path,
                 lambda p: frame.drop(columns=['record']).to_csv(p, index=False))

    def close(self) -> None:
        """Write the table, then fold the journal into it (remove the journal).

        With no records yet the journal goes only if it is empty (a resumed store's older
        journal is kept until its cells are in a table).
        """
        self.write()
        if self._journal is not None:
            self._journal.close()
            self._journal = None
        if self.journal_path.exists() and (self.records or
                                           not self.journal_path.stat().st_size):
            self.journal_path.unlink()
