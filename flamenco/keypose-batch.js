// SPDX-License-Identifier: GPL-3.0-or-later
// Flamenco job type "Keypose Batch": one task per manifest line and phase, each running
//   blender -b --factory-startup -P <repo>/addon/batch.py -- <the line's options> --phase <phase>
// Put this file in the Flamenco Manager's scripts/ folder. The manifest (runner/manifest.py:
// one line per video, the batch's options, '#' comments, "double quotes" around arguments
// with blanks; relative paths are relative to base_dir) is pasted into the job's settings, as
// Flamenco compiles jobs without reading files. A line's phases run in order, each waiting
// for the one before; lines are independent, so a failing line (a missing video: exit code 2)
// stops only its own later phases.

const JOB_TYPE = {
    label: "Keypose Batch",
    description: "Keypose Mocap: analyse, reconstruct and render the videos of a manifest",
    settings: [
        { key: "manifest", type: "string", required: true,
          description: "The manifest's lines: one video per line, the batch's options" },
        { key: "base_dir", type: "string", subtype: "dir_path", required: true,
          description: "Folder that relative paths of the manifest start from" },
        { key: "repo", type: "string", subtype: "dir_path", required: true,
          description: "The Keypose Mocap checkout as the workers see it" },
        { key: "phases", type: "string", default: "analyse,reconstruct,render",
          description: "Comma-separated phases, run in this order per video (or 'all')" },
    ],
};

const PHASES = ["analyse", "reconstruct", "render", "all"];
const PATH_OPTIONS = ["--video", "--out", "--annotations", "--reference-camera", "--reference-video",
                      "--simulate-annotator"];

// Split one line like a shell would for the manifest's needs: blanks separate, quotes group,
// '#' outside quotes starts a comment.
function splitLine(text) {
    const out = [];
    let cur = null, quote = null;
    for (const ch of text) {
        if (quote) {
            if (ch === quote) quote = null; else cur += ch;
        } else if (ch === '"' || ch === "'") {
            quote = ch;
            if (cur === null) cur = "";
        } else if (ch === "#") {
            break;
        } else if (/\s/.test(ch)) {
            if (cur !== null) { out.push(cur); cur = null; }
        } else {
            cur = (cur === null ? "" : cur) + ch;
        }
    }
    if (quote) throw new Error("unclosed quote");
    if (cur !== null) out.push(cur);
    return out;
}

function joinPath(base, path) {
    if (path.startsWith("/") || /^[A-Za-z]:[\\/]/.test(path)) return path;
    return base.replace(/[\\/]+$/, "") + "/" + path;
}

function parseManifest(text, baseDir) {
    const entries = [];
    text.split(/\r?\n/).forEach((line, i) => {
        let argv;
        try {
            argv = splitLine(line);
        } catch (e) {
            print(`manifest line ${i + 1}: ${e.message}; skipped`);
            return;
        }
        if (argv.length === 0) return;
        for (let k = 0; k < argv.length - 1; k++) {
            if (PATH_OPTIONS.includes(argv[k])) argv[k + 1] = joinPath(baseDir, argv[k + 1]);
        }
        const missing = ["--video", "--out"].filter(f => argv.indexOf(f) < 0 || argv.indexOf(f) === argv.length - 1);
        if (missing.length) {
            print(`manifest line ${i + 1}: needs ${missing.join(" and ")}; skipped`);
            return;
        }
        if (argv.includes("--phase")) {
            print(`manifest line ${i + 1}: --phase is chosen by the job, not per line; skipped`);
            return;
        }
        const out = argv[argv.indexOf("--out") + 1];
        entries.push({ line: i + 1, argv: argv, name: out.replace(/[\\/]+$/, "").split(/[\\/]/).pop() });
    });
    return entries;
}

function compileJob(job) {
    const settings = job.settings;
    const phases = String(settings.phases || "all").split(",").map(p => p.trim()).filter(p => p);
    for (const p of phases) {
        if (!PHASES.includes(p)) throw new Error(`unknown phase ${p}; phases are ${PHASES.join(", ")}`);
    }
    const script = joinPath(settings.repo, "addon/batch.py");
    for (const entry of parseManifest(settings.manifest, settings.base_dir)) {
        let previous = null;
        for (const phase of phases) {
            const task = author.Task(`line ${entry.line} ${entry.name}: ${phase}`, "blender");
            task.addCommand(author.Command("blender-render", {
                exe: "{blender}",
                exeArgs: "{blenderArgs}",
                argsBefore: [],
                blendfile: "",
                args: ["--factory-startup", "-P", script, "--", ...entry.argv, "--phase", phase],
            }));
            if (previous !== null) task.addDependency(previous);
            job.addTask(task);
            previous = task;
        }
    }
}
