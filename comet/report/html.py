"""The pieces of the self-contained HTML pages (``comet report``, ``comet viz``): figures
inline as data URIs, so a page is one file that fetches nothing."""

from __future__ import annotations

import base64
import html
from pathlib import Path

STYLE = ("body{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em}"
         "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 6px;"
         "font-size:13px}img{max-width:100%}pre{font-size:11px;background:#f6f6f6}")


def head(title: str) -> str:
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}"
            f"</title><style>{STYLE}</style></head><body>")


def figure(caption: str, png: Path) -> str:
    data = base64.b64encode(png.read_bytes()).decode()
    e = html.escape(caption)
    return (f"<figure><img alt='{e}' src='data:image/png;base64,{data}'>"
            f"<figcaption>{e}</figcaption></figure>")
