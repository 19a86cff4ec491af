// The screenshot button of both pages: draw a frame, then save the canvas as a PNG.
export function bindScreenshot(button: HTMLElement, canvas: HTMLCanvasElement, frame: () => void, filename: string) {
  button.addEventListener("click", () => {
    frame();
    const a = document.createElement("a");
    a.href = canvas.toDataURL("image/png");
    a.download = filename;
    a.click();
  });
}
