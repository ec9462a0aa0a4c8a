"""The project's one markdown table writer (pandas' ``to_markdown``), for ``results/`` and the
notebook."""

import math

import pandas as pd


def markdown_table(
    frame: pd.DataFrame,
    formats: dict[str, str] | None = None,
    digits: int = 4,
    index: bool = True,
) -> str:
    """GitHub markdown of ``frame`` (with its index as the first column when ``index``): a
    column named in ``formats`` is written with that format string (``"{:.2f}"``), any other
    float to ``digits`` significant digits; NaN and missing cells as ``-``."""
    formats = formats or {}

    def cell(value, column) -> str:
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return "-"
        if column in formats:
            return formats[column].format(value)
        return f"{value:.{digits}g}" if isinstance(value, float) else str(value)

    text = pd.DataFrame(
        {column: [cell(v, column) for v in frame[column].tolist()] for column in frame.columns},
        index=frame.index,
    )
    if index:
        names = [str(n) for n in frame.index.names if n is not None]
        text.index = [
            ", ".join(map(str, i)) if isinstance(i, tuple) else str(i) for i in text.index
        ]
        text.index.name = ", ".join(names) or None
    return text.to_markdown(index=index, disable_numparse=True) + "\n"
