// Runs a Flamenco job-type file against a fake `author` API: node flamenco_harness.js JOBTYPE.js SETTINGS_JSON
const fs = require("fs");
const vm = require("vm");
const tasks = [];
const printed = [];
const author = {
    Task: (name, type) => ({ name, type, commands: [], deps: [],
                             addCommand(c) { this.commands.push(c); },
                             addDependency(t) { this.deps.push(t.name); } }),
    Command: (type, params) => ({ type, params }),
};
const job = { name: "test job", settings: JSON.parse(process.argv[3]), addTask(t) { tasks.push(t); } };
const context = { author, print: (...a) => printed.push(a.join(" ")) };
vm.createContext(context);
vm.runInContext(fs.readFileSync(process.argv[2], "utf8") + "\nthis.JOB_TYPE = JOB_TYPE; this.compileJob = compileJob;", context);
context.compileJob(job);
console.log(JSON.stringify({ job_type: context.JOB_TYPE, printed,
                             tasks: tasks.map(t => ({ name: t.name, type: t.type, commands: t.commands, deps: t.deps })) }));
