"""``faceskin view MODEL [--db DB] [--port P] [--no-browser]``: the model in a web browser (three.js, on 127.0.0.1).

MODEL is a model bundle (the page renders the model's own terms) or an
exported ``.glb`` (the page opens it with three.js's GLTFLoader). With
``--db``, the page has a slider per trait of the database (its
``analysis/traits.npz``): the surface BRDF blended in the shader, the albedo
edited by the server (:mod:`faceskin.viewer.traits`).
"""

from __future__ import annotations

from pathlib import Path

import typer


def view(
    model_path: Path = typer.Argument(..., help="Model bundle (e.g. out/fit after `make demo`), or an exported .glb."),
    db: Path | None = typer.Option(None, "--db", help="A face database analysed by `faceskin analyze DB DB/analysis`: "
                                                      "a slider per trait (as `faceskin edit --db DB --trait`)."),
    port: int = typer.Option(8765, "--port", help="Port on 127.0.0.1 (0: any free port)."),
    no_browser: bool = typer.Option(False, "--no-browser", help="Serve only; do not open a browser."),
) -> None:
    """Serve the interactive viewer of a model bundle on 127.0.0.1 until interrupted (Ctrl-C)."""
    import threading
    import webbrowser

    from faceskin.errors import InputError
    from faceskin.io.model_bundle import read_model
    from faceskin.viewer.assets import build_assets
    from faceskin.viewer.glb import GLB_PAGE, glb_assets
    from faceskin.viewer.server import ViewerServer, check_port

    check_port(port)  # before the model is read and its assets built (seconds)
    traits = None
    if model_path.suffix.lower() == ".glb":
        if db is not None:
            raise InputError("--db needs a model bundle, not an exported .glb")
        assets, index = glb_assets(model_path), GLB_PAGE
    else:
        model = read_model(model_path)
        if db is not None:
            from faceskin.viewer.traits import open_traits

            traits = open_traits(db, model)
        assets, index = build_assets(model, traits=traits), "index.html"
    with ViewerServer(assets, port=port, index=index, traits=traits) as server:
        typer.echo(f"faceskin view: serving {model_path} at {server.url} (Ctrl-C to stop)")
        if not no_browser:
            webbrowser.open(server.url)
        try:
            threading.Event().wait()
        except KeyboardInterrupt:
            typer.echo("faceskin view: stopped")
