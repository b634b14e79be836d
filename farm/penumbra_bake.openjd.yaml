# Open Job Description template: one Penumbra lightmap bake split into tile
# tasks (each bakes its rows of every receiver into a partial result) and one
# merge task (assembles the maps, dilates the margin, writes the files and
# stats exactly as a one-machine bake does). Runs on AWS Deadline Cloud and
# any farm that runs Open Job Description; on one machine:
#   openjd run farm/penumbra_bake.openjd.yaml --run-dependencies --step Merge \
#       -p BlendFile=/shared/level.blend -p OutputDir=/shared/lightmaps -p Tiles=8
# Settings not given here (receivers, resolution, quality, seed, mode...) come
# from the scene's Penumbra panel settings saved in the .blend file, so every
# task bakes the same request. See farm/README.md.
specificationVersion: jobtemplate-2023-09
name: "Penumbra bake of {{RawParam.BlendFile}}"
description: "Penumbra soft-shadow lightmaps baked in {{Param.Tiles}} tiles, then merged."
parameterDefinitions:
  - name: BlendFile
    type: PATH
    objectType: FILE
    dataFlow: IN
    description: "The .blend file to bake (read only; never modified)."
  - name: OutputDir
    type: PATH
    objectType: DIRECTORY
    dataFlow: OUT
    description: "Folder on storage every worker shares: the partial results and the maps go there."
  - name: Tiles
    type: INT
    default: 8
    minValue: 1
    maxValue: 4096
    description: "How many tile tasks the bake is split into (rows of every receiver)."
  - name: Blender
    type: STRING
    default: "blender"
    minLength: 1
    description: "The Blender executable on the workers, with the Penumbra extension installed and enabled."
  - name: Scene
    type: STRING
    default: ""
    description: "Scene to bake (empty: the file's active scene)."
steps:
  - name: BakeTiles
    parameterSpace:
      taskParameterDefinitions:
        - name: Tile
          type: INT
          range: "1-{{Param.Tiles}}"
    script:
      actions:
        onRun:
          command: "{{Param.Blender}}"
          # --overwrite: a retried task replaces its own partial result.
          args: ["--background", "--command", "penumbra", "bake", "{{Param.BlendFile}}",
                 "--output", "{{Param.OutputDir}}", "--tile", "{{Task.Param.Tile}}/{{Param.Tiles}}",
                 "--scene", "{{Param.Scene}}", "--overwrite"]
          cancelation:
            mode: NOTIFY_THEN_TERMINATE
  - name: Merge
    dependencies:
      - dependsOn: BakeTiles
    script:
      actions:
        onRun:
          command: "{{Param.Blender}}"
          args: ["--background", "--command", "penumbra", "merge", "{{Param.BlendFile}}",
                 "--output", "{{Param.OutputDir}}", "--tiles", "{{Param.Tiles}}", "--scene", "{{Param.Scene}}"]
          cancelation:
            mode: NOTIFY_THEN_TERMINATE
