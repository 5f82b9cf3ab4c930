"""HTML building blocks of the QA and diff reports: one self-contained page.

Everything is inline: the style sheet, the figures (``<svg>`` in the QA
report, ``data:image/png;base64`` in the diff) and one small script that
checks, once the page has loaded, that every image decoded, that no script
failed and that every text of every inline SVG lies inside its SVG (a label
outside is clipped), and writes the verdict into ``<body data-report-status=...>`` and the
title (the browser test reads it). No external resource is referenced, so the
page opens offline.
"""

from __future__ import annotations

import base64
import math

STYLE = """
body{font-family:system-ui,-apple-system,"Segoe UI",sans-serif;margin:1.5em auto;max-width:1180px;color:#222;
     padding:0 1em;line-height:1.35}
h1{font-size:1.5em;margin-bottom:.2em} h2{border-bottom:2px solid #ccd;padding-bottom:.2em;margin-top:2em}
h3{margin-top:1.4em;font-size:1.05em}
table{border-collapse:collapse;margin:.5em 0;font-size:.85em}
th,td{border:1px solid #ccd;padding:.15em .5em;text-align:right;vertical-align:top}
th{background:#eef}
td.l,th.l{text-align:left}
.banner{background:#fff3cd;border:2px solid #e0a800;padding:.5em 1em;font-weight:bold;margin:.5em 0}
.failed{color:#b00020;font-weight:bold} .warned{color:#a15c00;font-weight:bold} .passed{color:#1b7f3b}
.missing{color:#666;font-style:italic}
.note{color:#444;font-size:.9em}
img{max-width:100%;display:block;margin:.4em 0}
nav a{margin-right:1em}
svg.fig{display:block;max-width:100%;height:auto;margin:.2em 0 1em}
figure{margin:1.2em 0} figcaption{font-weight:bold;font-size:.95em}
details{margin:.5em 0} summary{cursor:pointer;color:#225}
.verdict{font-size:1.15em;font-weight:bold;margin:.6em 0;padding:.4em .8em;border:2px solid currentColor}
p.pre{white-space:pre-wrap;font-family:monospace}
a.top{font-size:.6em;font-weight:normal;margin-left:1em}
"""

# Runs after every image has loaded or failed; any script error lands in the same status.
STATUS_SCRIPT = """
(function(){
  var errors=[];
  window.addEventListener('error',function(e){errors.push(String(e.message||e));});
  window.addEventListener('load',function(){
    var imgs=document.getElementsByTagName('img'),bad=[];
    for(var i=0;i<imgs.length;i++){if(!(imgs[i].complete&&imgs[i].naturalWidth>0)){bad.push(imgs[i].alt);}}
    // every label of every inline figure inside its own <svg> (outside, the browser clips it)
    var svgs=document.querySelectorAll('svg.fig'),clipped=[];
    for(var j=0;j<svgs.length;j++){
      var box=svgs[j].getBoundingClientRect(),texts=svgs[j].getElementsByTagName('text');
      for(var k=0;k<texts.length;k++){
        var t=texts[k].getBoundingClientRect();
        if(t.width>0&&(t.left<box.left-1||t.right>box.right+1||t.top<box.top-1||t.bottom>box.bottom+1)){
          clipped.push(texts[k].textContent);}
      }
    }
    var ok=bad.length===0&&errors.length===0&&clipped.length===0;
    document.body.setAttribute('data-report-status',ok?'ok':'failed');
    document.body.setAttribute('data-images-total',String(imgs.length));
    document.body.setAttribute('data-images-broken',String(bad.length));
    document.body.setAttribute('data-script-errors',String(errors.length));
    document.body.setAttribute('data-figures-total',String(svgs.length));
    document.body.setAttribute('data-labels-clipped',String(clipped.length));
    document.body.setAttribute('data-clipped-labels',clipped.slice(0,5).join(' | '));
    document.title=(ok?'[ok] ':'[failed] ')+document.title;
  });
})();
"""


def esc(text) -> str:
    # markupsafe's escape, the one the Jinja2 templates apply: the same text gives the same bytes in both
    from markupsafe import escape

    return str(escape(str(text)))


def fmt(value, digits: int = 4) -> str:
    """A number for a table cell: ``digits`` significant digits; ``—`` for none."""
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return esc(repr(value))
        return f"{value:.{digits}g}"
    return esc(value)


def table(headers, rows, left: int = 1) -> str:
    """An HTML table; the first ``left`` columns are left-aligned (names), the rest numbers."""
    def cell(tag, i, v):
        cls = ' class="l"' if i < left else ""
        return f"<{tag}{cls}>{v if isinstance(v, Raw) else fmt(v)}</{tag}>"
    head = "".join(cell("th", i, h if isinstance(h, Raw) else Raw(esc(h))) for i, h in enumerate(headers))
    body = "".join("<tr>" + "".join(cell("td", i, v) for i, v in enumerate(row)) + "</tr>" for row in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


class Raw(str):
    """Markup that :func:`table` must not escape."""


def img(png: bytes, alt: str) -> str:
    data = base64.b64encode(png).decode("ascii")
    return f'<img alt="{esc(alt)}" src="data:image/png;base64,{data}">'


def status(word: str) -> Raw:
    """``passed`` / ``failed`` / ``warned`` coloured."""
    return Raw(f'<span class="{esc(word)}">{esc(word)}</span>')


def document(title: str, body: str) -> str:
    """The whole page."""
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{esc(title)}</title><style>{STYLE}</style><script>{STATUS_SCRIPT}</script></head>"
            f"<body>\n{body}\n</body></html>\n")
