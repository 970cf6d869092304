"""``skingrip label``: the review page, imported labels and reviewer agreement.

* ``skingrip label [--study DIR] --reviewer NAME [--no-browser] [--port 0]`` serves the review
  page on 127.0.0.1, prints its URL (with the token) and opens the browser; Ctrl-C stops it
  (exit 0, "review server stopped");
* ``skingrip label import PATH --reviewer NAME [--label cream] [--json]`` imports labelme or
  COCO labels as the reviewer's masks;
* ``skingrip label agreement [--json]`` Dice and ICC(2,1) between reviewers and the automatic masks.

The reviewer's name may come from ``$SKINGRIP_OPERATOR``. Thin: parse, call the library
(:mod:`skingrip_cli.usecases.review`, :mod:`.label_import`, :mod:`.agreement`), render.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from skingrip_cli.cli.options import JsonOpt, StudyOpt, study_dir

ReviewerOpt = Annotated[
    Optional[str],
    typer.Option("--reviewer", help="Who reviews (else the operator: --operator, $SKINGRIP_OPERATOR).", show_default=False),
]


def _study_dir(ctx: typer.Context, study: Optional[Path]) -> Optional[Path]:
    if study is not None:
        return study
    parent = ctx.parent if ctx.parent is not None and ctx.parent.command.name == "label" else None
    if parent is not None and parent.params.get("study") is not None:
        return parent.params["study"]
    return study_dir(ctx, None)


def _reviewer(ctx: typer.Context, reviewer: Optional[str]) -> str:
    from skingrip_cli.errors import UsageError
    from skingrip_cli.study.audit import given_operator

    if reviewer is None and ctx.parent is not None and ctx.parent.command.name == "label":
        reviewer = ctx.parent.params.get("reviewer")
    name = (reviewer or given_operator() or "").strip()  # else the operator: --operator, $SKINGRIP_OPERATOR
    if not name:
        raise UsageError("give the reviewer's name: --reviewer NAME (or --operator NAME, or set $SKINGRIP_OPERATOR)")
    return name


def label(
    ctx: typer.Context,
    reviewer: ReviewerOpt = None,
    browser: Annotated[bool, typer.Option("--browser/--no-browser", help="Open the page in the default browser.")] = True,
    port: Annotated[int, typer.Option("--port", help="Port on 127.0.0.1 (0: a free one).")] = 0,
    study: StudyOpt = None,
):
    """Serve the review page of the study's images until Ctrl-C: correct the automatic cream
    masks (brush, eraser, polygon); each save is a new reviewed mask version and rescores the view."""
    if ctx.invoked_subcommand is not None:
        return
    from skingrip_cli.study.study import find_study_dir
    from skingrip_cli.usecases.review import ReviewServer

    name = _reviewer(ctx, reviewer)
    server = ReviewServer(find_study_dir(_study_dir(ctx, study)), name, port=port)
    typer.echo(f"Review page for {name}: {server.url}")
    typer.echo("Ctrl-C stops the server.")
    if browser:
        import webbrowser

        webbrowser.open(server.url)
    try:
        server.serve()
    except KeyboardInterrupt:
        pass
    typer.echo("review server stopped")


def label_import(
    ctx: typer.Context,
    path: Annotated[Path, typer.Argument(help="A labelme JSON file, a directory of them, or a COCO JSON file (CVAT's export).")],
    reviewer: ReviewerOpt = None,
    label: Annotated[str, typer.Option("--label", help="The label (labelme) or category (COCO) of the cream.")] = "cream",
    json_out: JsonOpt = False,
    study: StudyOpt = None,
):
    """Import cream masks labelled elsewhere (labelme, COCO) as the reviewer's masks; everything is
    checked first, and nothing is stored if anything is wrong."""
    from skingrip_cli.study.study import open_study
    from skingrip_cli.usecases.label_import import import_labels

    name = _reviewer(ctx, reviewer)
    with open_study(_study_dir(ctx, study)) as s:
        r = import_labels(s, path, name, label)
    if json_out:
        from skingrip_cli.cli.render import print_json

        print_json(r)
        return
    typer.echo(f"Imported {len(r['masks'])} masks by {r['reviewer']} (label {r['label']!r}) from {path}.")
    for sc in r["scores"]:
        typer.echo(f"  {sc['participant']} slot {sc['slot']} attempt {sc['attempt']} {sc['view']}: {sc['percent']:.1f} % cleaned "
                   f"({sc['before_px']} -> {sc['after_px']} px)")
    for u in r["unscored"]:
        typer.echo(f"  {u['participant']} slot {u['slot']} attempt {u['attempt']} {u['view']}: not scored: {u['reason']}")


def _fmt(x, spec=".3f") -> str:
    return "-" if x is None else format(x, spec)


def label_agreement(ctx: typer.Context, json_out: JsonOpt = False, study: StudyOpt = None):
    """Agreement of the masks: Dice per image (median, min) and ICC(2,1) of the cleaning % between
    every two reviewers and between the automatic masks and each reviewer."""
    from skingrip_cli.analysis.agreement import agreement_summary
    from skingrip_cli.study.study import open_study

    with open_study(_study_dir(ctx, study)) as s:
        doc = agreement_summary(s)
    if json_out:
        from skingrip_cli.cli.render import print_json

        print_json(doc)
        return
    typer.echo(f"{doc['images']} images; reviewers: {', '.join(doc['reviewers']) or 'none yet'}")
    if not doc["pairs"]:
        typer.echo("No reviewed or imported masks yet: nothing to compare.")
    for p in doc["pairs"]:
        d, i = p["dice"], p["icc"]
        icc = _fmt(i["value"]) if i["value"] is not None else f"- ({i['note']})"
        typer.echo(f"{p['a']} vs {p['b']}: Dice median {_fmt(d['median'])} min {_fmt(d['min'])} over {d['n']} images; "
                   f"ICC(2,1) {icc} over {i['n']} views")
