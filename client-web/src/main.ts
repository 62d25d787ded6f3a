// The browser editor's entry point: one Editor for the page, reachable from the console and
// from tests as window.cadmesh.

import { Editor } from "./ui/app.js";

const editor = new Editor();
(window as unknown as { cadmesh: Editor }).cadmesh = editor;
void editor.start();
