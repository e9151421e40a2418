"""On-disk episode format: one HDF5 file per episode with flow labels for every step (hinflow's own, versioned;
hinflow.data.atm converts to and from ATM's layout).

    /root                      attrs: schema_version, task, env_id (the simulator env the task variant runs on;
                               absent in files from before variants: the stock env), task_id, kind ("videos" | "demos" | "rollouts"), seed,
                               num_steps, image_size, flow_horizon, success (episode-level, evaluation only),
                               success_recorded (False when success is unknown: imported videos, relabelled
                               rollouts; absent = True),
                               point_groups (JSON [[name, count], ...] of the third-person query points),
                               body_names (JSON, segmentation id -> body name)
    /root/actions              (T, A) float32            demos and rollouts: videos carry no actions
    /root/proprio              (T, P) float32            the task's TaskSpec.proprio fields, in order
    /root/success              (T,) bool                 per step, for evaluation only
    /root/robot_qpos           (T, 9) float32            the arm's 7 joint positions, then its 2 finger joints
                                                         (optional: simulator episodes; ATM's joint/gripper_states)
    /root/task_emb             (E,) float32              one-hot task id over the task registry
    /root/<view>/video         (T, 3, H, W) uint8        view in {"third", "wrist"}
    /root/<view>               attrs: point_sets (absent = 1): N is point_sets independent draws side by side
    /root/<view>/points        (T, N, 2) float32         query points sampled at t, in [0, 1] (x / W, y / H)
    /root/<view>/tracks        (T, H_f + 1, N, 2) float32  their positions at t, t+1, ..., t+H_f (x / W, y / H: in
                                                         [0, 1] inside the image, outside it where a point left
                                                         the view, e.g. the moving wrist camera's: vis False)
    /root/<view>/vis           (T, H_f + 1, N) bool      visibility of each position
    /root/<view>/past          (T, N, 2) float32         where the points queried at t were at t - 1 (optional)
    /root/<view>/past_vis      (T, N) bool               (optional; velocity baselines use these)
    /root/third/seg            (T, H, W) uint8           segmentation ids of the third-person view
    /root/<view>/fixed_tracks  (T, M, 2) float32         one point set through the whole video (optional: ATM imports)
    /root/<view>/fixed_vis     (T, M) bool

T counts steps (observation t is what the actor saw before action t); positions past the last frame repeat
the last frame. H_f = 16.
"""
SCHEMA_VERSION = 1
VIEW_KEYS = ("video", "points", "tracks", "vis")
# videos: action-free; demos: expert, with actions; rollouts: the policy's own online episodes, relabelled in hindsight
KINDS = ("videos", "demos", "rollouts")
REQUIRED_ROOT_ATTRS = ("schema_version", "task", "kind", "num_steps", "image_size", "flow_horizon")
