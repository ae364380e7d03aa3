"""Offline pipelines: every data generator, trainer, calibration and measurement that makes a file
under ``vista_mani/data/models/`` or a docs page. Runtime code (envs, agents, eval) never imports
this package; the CLI (``vista_mani/cli.py``: ``DATA_COMMANDS``, ``TRAIN_COMMANDS``,
``RESULTS_COMMANDS``) and the tests do.

In the order the files flow (``data/models`` is ``vista_mani/data/models``)::

    1. data for models (rendered sets under runs/; the agent reads cooccurrence.json itself)
    vista-mani data cooccurrence  cooccurrence.py        -> data/models/cooccurrence.json
    vista-mani data localizer     localizer_data.py      -> runs/localizer_data/{train,val}.npz
    vista-mani data semantic      semantic_data.py       -> runs/semantic_data/{train,val}.npz
    vista-mani data imagine       imagination_data.py    -> runs/imagination_data/{train,val}.npz

    2. training and calibration -> data/models/* (weights + a .json model card each)
    vista-mani train localizer    localizer_train.py     -> localizer_learned.{pt,json} (v1, learned_text)
    vista-mani train semantic     semantic_train.py      -> localizer_semantic.{pt,json} (v2, learned)
    vista-mani train imagination  diffusion_train.py     -> imagination_diffusion.{pt,json},
                                                            imagination_retrieval.npz,
                                                            caption_priors.json
    vista-mani train paf          paf_train.py           -> paf.{pt,json} (goal-conditioned; its
                                  + paf_goal_data.py        data: runs/paf_goal, built from
                                                            runs/semantic_data + imaginations)
    vista-mani train ais          ais_calibrate.py       -> ais_thresholds.json (vista runs on
                                                            train episodes: runs/ais_calibration)
    vista-mani train reasoner     reasoner_traces.py     -> reasoner_hf.json,
                                  + reasoner_lora.py        reasoner_hf/{base,lora} (labels the
                                                            ais runs' decisions, fine-tunes hf)
    vista-mani train route-parser route_parser_train.py  -> route_parser.{pt,json} (R2R instruction
                                  + route_parser_data.py    tagger; data from the train routes'
                                                            gold sub-instructions)

    3. measurements and pages
    vista-mani results localizer    localizer_measure.py -> data/models/localizer_measurements.json,
                                                          docs/localizer.md (v1: localizer_train.py
                                                          evaluate, printed)
    vista-mani results imagination  imagination_measure.py
                                    -> data/models/imagination_measurements.json,
                                       docs/imagination_contact_sheet.png, docs/models.md

Closed-loop tuning of agents uses the held-out TRAIN episodes of :mod:`.heldout` (never val).

Shared by the pipelines: :mod:`.train_loop` (schedule, early stopping, bit-exact checkpoints of the
three trainers) and :mod:`.files` (the file hashes in manifests and cards). The other results pages
(``results baselines``, ``results vista``) evaluate policies and live in ``vista_mani.eval.pages``.
"""
