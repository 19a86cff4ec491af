"""``faceskin view MODEL [--port P] [--no-browser]``: the model in a web browser (three.js, served on 127.0.0.1).

MODEL is a model bundle (the page renders the model's own terms) or an
exported ``.glb`` (the page opens it with three.js's GLTFLoader).
"""

from __future__ import annotations

from pathlib import Path

import typer


def view(
    model_path: Path = typer.Argument(..., help="Model bundle (e.g. out/fit after `make demo`), or an exported .glb."),
    port: int = typer.Option(8765, "--port", help="Port on 127.0.0.1 (0: any free port)."),
    no_browser: bool = typer.Option(False, "--no-browser", help="Serve only; do not open a browser."),
) -> None:
    """Serve the interactive viewer of a model bundle on 127.0.0.1 until interrupted (Ctrl-C)."""
    import threading
    import webbrowser

    from faceskin.io.model_bundle import read_model
    from faceskin.viewer.assets import build_assets
    from faceskin.viewer.glb import GLB_PAGE, glb_assets
    from faceskin.viewer.server import ViewerServer, check_port

    check_port(port)  # before the model is read and its assets built (seconds)
    if model_path.suffix.lower() == ".glb":
        assets, index = glb_assets(model_path), GLB_PAGE
    else:
        assets, index = build_assets(read_model(model_path)), "index.html"
    with ViewerServer(assets, port=port, index=index) as server:
        typer.echo(f"faceskin view: serving {model_path} at {server.url} (Ctrl-C to stop)")
        if not no_browser:
            webbrowser.open(server.url)
        try:
            threading.Event().wait()
        except KeyboardInterrupt:
            typer.echo("faceskin view: stopped")
