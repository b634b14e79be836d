// Flamenco job type: one Penumbra lightmap bake split into tile tasks (each
// bakes its rows of every receiver into a partial result in the output
// folder) and one merge task that waits for them all and writes the maps and
// stats exactly as a one-machine bake does. Copy this file into the Flamenco
// Manager's scripts/ folder and restart the Manager; see farm/README.md.
//
// Every task runs
//   {blender} --background --command penumbra bake|merge ...
// so the workers need Blender with the Penumbra extension installed and
// enabled; {blender} is Flamenco's two-way variable for Blender's executable.
// Bake settings (receivers, resolution, quality, seed, mode...) come from the
// scene's Penumbra panel settings saved in the .blend file.

const JOB_TYPE = {
  label: "Penumbra Lightmap Bake",
  description: "Penumbra soft-shadow lightmaps baked in tiles on many workers, then merged",
  settings: [
    // Set by the Flamenco add-on when the job is submitted from Blender.
    { key: "blendfile", type: "string", required: true, visible: "web",
      description: "The .blend file to bake (read only)" },
    { key: "output_dir", type: "string", subtype: "dir_path", required: true, visible: "submission",
      description: "Folder on the shared storage: the partial results and the maps go there" },
    { key: "tiles", type: "int32", default: 8, required: true, visible: "submission",
      description: "Tile tasks to split the bake into (1 to 4096)" },
    { key: "scene", type: "string", default: "", visible: "submission",
      description: "Scene to bake (empty: the file's active scene)" },
  ],
};

function penumbraArgs(command, settings, extra) {
  const args = ["--background", "--command", "penumbra", command, settings.blendfile,
                "--output", settings.output_dir].concat(extra);
  if (settings.scene) {
    args.push("--scene", settings.scene);
  }
  return args;
}

function compileJob(job) {
  const s = job.settings;
  const tiles = Number(s.tiles);
  if (!Number.isInteger(tiles) || tiles < 1 || tiles > 4096) {
    throw "Tiles must be a whole number from 1 to 4096";
  }
  const merge = author.Task("penumbra-merge", "misc");
  merge.addCommand(author.Command("exec", {
    exe: "{blender}",
    args: penumbraArgs("merge", s, ["--tiles", String(tiles)]),
  }));
  for (let i = 1; i <= tiles; i++) {
    const task = author.Task(`penumbra-tile-${i}-of-${tiles}`, "blender");
    // --overwrite: a task Flamenco retries replaces its own partial result.
    task.addCommand(author.Command("exec", {
      exe: "{blender}",
      args: penumbraArgs("bake", s, ["--tile", `${i}/${tiles}`, "--overwrite"]),
    }));
    job.addTask(task);
    merge.addDependency(task);
  }
  job.addTask(merge);
}
