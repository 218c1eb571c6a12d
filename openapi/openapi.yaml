openapi: 3.0.3
info:
  title: evomotion
  version: 0.1.0
  description: |
    Human-like, torque-efficient reaching motions for a robot arm, synthesised in a fraction of a
    millisecond from an evolved database of motion primitives (a snapshot). Operators evolve
    databases in background jobs and hot-swap the snapshot the service answers from.

    Units are SI everywhere: metres, seconds, radians, newton-metres. Joint vectors list the
    joints base to tip, in the order of `joint_names`.

    Every error is `application/problem+json` (RFC 9457) with a `type` from the list in the
    `Problem` schema and a `detail` that says what to change.

    Admin operations (evolve, cancel, upload, activate) need `Authorization: Bearer <token>`
    when the server has `EVOMOTION_ADMIN_TOKEN` set, and answer only loopback clients when it
    has not; a request with two `Authorization` headers is refused (400).

    Any route may answer, before routing, 400 (a bad, negative or repeated `Content-Length`,
    `Transfer-Encoding` with `Content-Length`, a version other than HTTP/1.0 or HTTP/1.1, an
    HTTP/1.1 request without `Host` or any request with two, RFC 9112 §3.2), 413 (a declared
    `Content-Length` over the route's limit, at once), 414 (a request line over 16 KiB), 431 (a
    head over 64 KiB or with more than 100 headers), 501 (a transfer coding other than
    `chunked`, such as `gzip, chunked`, RFC 9112 §6.1), and 503 with `Retry-After`
    when every connection the service can hold is busy; each as a problem, and the connection
    is then closed. A disk that refuses a write is answered 507 (no space left) or 503 (a
    read-only snapshot directory), naming the operating system's error, and changes nothing.

    Forms and codings of answers. `POST /generate` and `POST /generate/batch` answer JSON by
    default, and CBOR (`application/cbor`, RFC 8949) when the request's `Accept` prefers it (a
    higher q, or `application/cbor` named where JSON comes only by a wildcard); their sample
    arrays are then RFC 8746 typed arrays (tag 86, float64 little-endian) that a client maps
    without parsing numbers (`numpy.frombuffer(b, '<f8')`). An `Accept` that allows neither
    form is answered 406. Every route codes its answer in zstd or gzip when the request's
    `Accept-Encoding` asks for it (zstd first at equal q; never event streams or bodies under
    32 bytes), and not at all otherwise; an `Accept-Encoding` that allows none of zstd, gzip
    and identity (`identity;q=0` alone, `*;q=0`) is answered 406 by any route, before routing.
    Errors are `application/problem+json` whatever the request accepts.
  license:
    name: MIT
servers:
  - url: http://127.0.0.1:8080
tags:
  - name: motion
  - name: jobs
  - name: snapshots
  - name: operations
paths:
  /generate:
    post:
      tags: [motion]
      operationId: generate
      summary: One reaching motion for one target, from the active snapshot.
      requestBody:
        required: true
        content:
          application/json:
            schema: { $ref: '#/components/schemas/GenerateRequest' }
            example: { target: [0.35, -0.25, 0.05], duration: 1.2, rate_hz: 50 }
      responses:
        '200':
          description: >-
            The motion (layout of ROS trajectory_msgs/JointTrajectory), as JSON unless the
            request's `Accept` prefers `application/cbor` (see "Forms and codings of answers"
            above): then the same document as CBOR (RFC 8949), the same members in the same
            order, each point's `positions`, `velocities`, `accelerations` and `effort` an RFC 8746
            typed array (tag 86, float64 little-endian: a byte string of 8 bytes a number), every
            other number a CBOR integer or float of the same value (floats in their shortest exact
            encoding).
          headers:
            Vary: { $ref: '#/components/headers/Vary' }
          content:
            application/json:
              schema: { $ref: '#/components/schemas/GenerateResponse' }
            application/cbor:
              schema: { type: string, format: binary }
        '400': { $ref: '#/components/responses/Problem' }
        '406': { $ref: '#/components/responses/Problem' }
        '413': { $ref: '#/components/responses/Problem' }
        '415': { $ref: '#/components/responses/Problem' }
        '422': { $ref: '#/components/responses/Problem' }
        '500': { $ref: '#/components/responses/Problem' }
        '503': { $ref: '#/components/responses/Problem' }
  /generate/batch:
    post:
      tags: [motion]
      operationId: generateBatch
      summary: Up to 256 requests in one call, answered in order from one snapshot.
      description: >-
        The answers of one batch may hold at most 100010 trajectory points in all (ten full-size
        answers); a batch whose answers would hold more is refused with a 422 naming the request
        at which the budget ran out (`index`, `max_points`).
      requestBody:
        required: true
        content:
          application/json:
            schema: { $ref: '#/components/schemas/BatchRequest' }
      responses:
        '200':
          description: >-
            One result per request, in order; each is an answer or a problem. As JSON unless the
            request's `Accept` prefers `application/cbor`, as for `POST /generate` (in CBOR, each
            item's problem is a CBOR map of the same members).
          headers:
            Vary: { $ref: '#/components/headers/Vary' }
          content:
            application/json:
              schema: { $ref: '#/components/schemas/BatchResponse' }
            application/cbor:
              schema: { type: string, format: binary }
        '400': { $ref: '#/components/responses/Problem' }
        '406': { $ref: '#/components/responses/Problem' }
        '413': { $ref: '#/components/responses/Problem' }
        '415': { $ref: '#/components/responses/Problem' }
        '422': { $ref: '#/components/responses/Problem' }
        '500': { $ref: '#/components/responses/Problem' }
        '503': { $ref: '#/components/responses/Problem' }
  /evolve:
    post:
      tags: [jobs]
      operationId: evolve
      summary: Start an evolve job over the worker pool (admin).
      security: [{ bearer: [] }, {}]
      requestBody:
        required: true
        content:
          application/json:
            schema: { $ref: '#/components/schemas/EvolveRequest' }
            example: { generations: 2, structure: type1, activate: true }
      responses:
        '202':
          description: Admitted; watch it at the `Location`.
          headers:
            Location:
              schema: { type: string }
              description: /jobs/{id}
          content:
            application/json:
              schema: { $ref: '#/components/schemas/Job' }
          links:
            GetJob:
              operationId: getJob
              parameters: { id: '$response.body#/id' }
              description: The admitted job.
            CancelJob:
              operationId: cancelJob
              parameters: { id: '$response.body#/id' }
              description: Cancel the admitted job.
        '400': { $ref: '#/components/responses/Problem' }
        '401': { $ref: '#/components/responses/Problem' }
        '403': { $ref: '#/components/responses/Problem' }
        '404': { $ref: '#/components/responses/Problem' }
        '413': { $ref: '#/components/responses/Problem' }
        '415': { $ref: '#/components/responses/Problem' }
        '422': { $ref: '#/components/responses/Problem' }
        '429':
          description: The job queue is full; retry after `Retry-After` seconds.
          headers:
            Retry-After:
              schema: { type: integer }
          content:
            application/problem+json:
              schema: { $ref: '#/components/schemas/Problem' }
        '500': { $ref: '#/components/responses/Problem' }
        '503': { $ref: '#/components/responses/Problem' }
        '507': { $ref: '#/components/responses/Problem' }
  /jobs:
    get:
      tags: [jobs]
      operationId: listJobs
      summary: Every job, oldest first (finished ones too, across restarts).
      responses:
        '200':
          description: The jobs.
          content:
            application/json:
              schema: { $ref: '#/components/schemas/JobList' }
        '500': { $ref: '#/components/responses/Problem' }
  /jobs/{id}:
    parameters:
      - { $ref: '#/components/parameters/JobId' }
    get:
      tags: [jobs]
      operationId: getJob
      summary: One job with its progress and per-generation history.
      responses:
        '200':
          description: The job.
          content:
            application/json:
              schema: { $ref: '#/components/schemas/Job' }
          links:
            CancelJob:
              operationId: cancelJob
              parameters: { id: '$response.body#/id' }
              description: Cancel this job (409 once it has finished).
        '400': { $ref: '#/components/responses/Problem' }
        '404': { $ref: '#/components/responses/Problem' }
        '500': { $ref: '#/components/responses/Problem' }
    delete:
      tags: [jobs]
      operationId: cancelJob
      summary: Cancel a queued or running job (admin).
      security: [{ bearer: [] }, {}]
      responses:
        '202':
          description: Cancellation asked for; a running job turns `cancelled` soon after.
          content:
            application/json:
              schema: { $ref: '#/components/schemas/Job' }
        '400': { $ref: '#/components/responses/Problem' }
        '401': { $ref: '#/components/responses/Problem' }
        '403': { $ref: '#/components/responses/Problem' }
        '404': { $ref: '#/components/responses/Problem' }
        '409': { $ref: '#/components/responses/Problem' }
        '500': { $ref: '#/components/responses/Problem' }
  /jobs/{id}/events:
    parameters:
      - { $ref: '#/components/parameters/JobId' }
    get:
      tags: [jobs]
      operationId: jobEvents
      summary: Server-sent events of a job.
      description: |
        `event: progress` with `{id, state, progress, row}` whenever the state or progress
        changes (`row` is the last completed generation's history row or null), then one
        `event: state` with the final Job record, then the stream ends.
      responses:
        '200':
          description: The event stream.
          content:
            text/event-stream:
              schema: { type: string }
        '400': { $ref: '#/components/responses/Problem' }
        '404': { $ref: '#/components/responses/Problem' }
        '500': { $ref: '#/components/responses/Problem' }
        '503':
          description: |
            Too many event streams are open, in all (`--max-event-streams`) or on this job
            (`--max-event-streams-per-job`); retry after `Retry-After` seconds or poll the job.
          headers:
            Retry-After:
              schema: { type: integer }
          content:
            application/problem+json:
              schema: { $ref: '#/components/schemas/Problem' }
  /snapshots:
    get:
      tags: [snapshots]
      operationId: listSnapshots
      summary: Every stored snapshot, by id.
      responses:
        '200':
          description: The snapshots.
          content:
            application/json:
              schema: { $ref: '#/components/schemas/SnapshotList' }
          links:
            GetFirstSnapshot:
              operationId: getSnapshot
              parameters: { id: '$response.body#/snapshots/0/id' }
              description: The first listed snapshot.
            ActivateFirstSnapshot:
              operationId: activateSnapshot
              parameters: { id: '$response.body#/snapshots/0/id' }
              description: Make the first listed snapshot the active one.
        '500': { $ref: '#/components/responses/Problem' }
    post:
      tags: [snapshots]
      operationId: uploadSnapshot
      summary: Upload a snapshot file (admin); verified before anything is written.
      security: [{ bearer: [] }, {}]
      requestBody:
        required: true
        description: A snapshot file (format `evomotion-snapshot`, see docs/ARCHITECTURE.md).
        content:
          application/json:
            schema: { type: object }
      responses:
        '200':
          description: The identical snapshot was stored already.
          content:
            application/json:
              schema: { $ref: '#/components/schemas/SnapshotInfo' }
          links:
            GetSnapshot:
              operationId: getSnapshot
              parameters: { id: '$response.body#/id' }
              description: The stored snapshot.
            ActivateSnapshot:
              operationId: activateSnapshot
              parameters: { id: '$response.body#/id' }
              description: Make the stored snapshot the active one.
        '201':
          description: Stored as `<id>.json`.
          headers:
            Location:
              schema: { type: string }
              description: /snapshots/{id}
          content:
            application/json:
              schema: { $ref: '#/components/schemas/SnapshotInfo' }
          links:
            GetSnapshot:
              operationId: getSnapshot
              parameters: { id: '$response.body#/id' }
              description: The stored snapshot.
            ActivateSnapshot:
              operationId: activateSnapshot
              parameters: { id: '$response.body#/id' }
              description: Make the stored snapshot the active one.
        '400': { $ref: '#/components/responses/Problem' }
        '401': { $ref: '#/components/responses/Problem' }
        '403': { $ref: '#/components/responses/Problem' }
        '409': { $ref: '#/components/responses/Problem' }
        '413': { $ref: '#/components/responses/Problem' }
        '415': { $ref: '#/components/responses/Problem' }
        '422': { $ref: '#/components/responses/Problem' }
        '500': { $ref: '#/components/responses/Problem' }
        '503': { $ref: '#/components/responses/Problem' }
        '507': { $ref: '#/components/responses/Problem' }
  /snapshots/active/history:
    get:
      tags: [snapshots]
      operationId: getActivationHistory
      summary: The active pointer's history, newest first (which snapshot, its checksum, when, by whom).
      description: |
        On a PostgreSQL store (`--store postgres://…`) this is the fleet's activation log, the
        same from every replica. On the directory store it is the history file
        `activation-history.jsonl` of the snapshot directory, which keeps the last 1000
        activations: each `POST /snapshots/{id}/activate` (`activated_by` `http`), each evolve
        job's activation (`job <id>`) and each start that changed the remembered snapshot
        (`start`). The path is a fixed segment, matched before `/snapshots/{id}`; a snapshot whose
        id is `active` keeps every `/snapshots/{id}/…` route.
      parameters:
        - name: limit
          in: query
          required: false
          description: Activations to list, newest first (default 100).
          schema: { type: integer, minimum: 1, maximum: 1000, default: 100 }
      responses:
        '200':
          description: The history.
          content:
            application/json:
              schema: { $ref: '#/components/schemas/ActivationHistory' }
        '400': { $ref: '#/components/responses/Problem' }
        '500': { $ref: '#/components/responses/Problem' }
        '503': { $ref: '#/components/responses/Problem' }
  /snapshots/{id}:
    parameters:
      - { $ref: '#/components/parameters/SnapshotId' }
    get:
      tags: [snapshots]
      operationId: getSnapshot
      summary: One snapshot with its full summary (robot, structure, primitives, history).
      responses:
        '200':
          description: The snapshot.
          content:
            application/json:
              schema: { $ref: '#/components/schemas/SnapshotDetail' }
          links:
            ActivateSnapshot:
              operationId: activateSnapshot
              parameters: { id: '$response.body#/id' }
              description: Make this snapshot the active one.
        '400': { $ref: '#/components/responses/Problem' }
        '404': { $ref: '#/components/responses/Problem' }
        '500': { $ref: '#/components/responses/Problem' }
  /snapshots/{id}/activate:
    parameters:
      - { $ref: '#/components/parameters/SnapshotId' }
    post:
      tags: [snapshots]
      operationId: activateSnapshot
      summary: Make a stored snapshot the active one (admin); one atomic swap, no failed request.
      security: [{ bearer: [] }, {}]
      responses:
        '200':
          description: Now active.
          content:
            application/json:
              schema: { $ref: '#/components/schemas/SnapshotInfo' }
          links:
            GetSnapshot:
              operationId: getSnapshot
              parameters: { id: '$response.body#/id' }
              description: The snapshot now active.
        '400': { $ref: '#/components/responses/Problem' }
        '401': { $ref: '#/components/responses/Problem' }
        '403': { $ref: '#/components/responses/Problem' }
        '404': { $ref: '#/components/responses/Problem' }
        '500': { $ref: '#/components/responses/Problem' }
        '503': { $ref: '#/components/responses/Problem' }
        '507': { $ref: '#/components/responses/Problem' }
  /snapshots/{id}/report:
    parameters:
      - { $ref: '#/components/parameters/ReportSnapshotId' }
      - { $ref: '#/components/parameters/GridX' }
      - { $ref: '#/components/parameters/GridY' }
      - { $ref: '#/components/parameters/GridZ' }
    get:
      tags: [snapshots]
      operationId: getSnapshotReport
      summary: The report of one snapshot (size, torque, jerk, reach, human-likeness, similarity, history).
      description: |
        Every number is computed from the snapshot (as `evomotion report` does): each target of a
        validation grid (`nx`×`ny`×`nz` cell centres of the box of the snapshot's conditions) is
        answered with the primitives' mean duration at 50 Hz from one rest posture, and the means
        go into `row`. The similarity is the RMS joint distance to the motions of a general
        structure: the snapshot itself when it is general (so 0), else its own primitives
        restructured as the default general structure `general:6` (`similarity_reference` says which). Human-likeness is the
        leave-one-subject-out RMS against the real reaches (null with fewer than two subjects).
        The answer lists its plots' URLs. Computed once per snapshot and grid, then cached.

        `pareto` holds the numbers of the plot `pareto`: torque cost against the
        hand's distance to people, one point per method. Points of kind `loso` come from leave one
        subject out on the snapshot's primitives: `distance_mm` is the mean chord-removed RMS
        fingertip distance between a method's motion and the held-out person's real reach (the
        measure of docs/RESULTS.md), `torque_cost` the mean ½∫‖τ‖²dt, `n` the reaches; the methods
        are `generated`, `quintic` (minimum jerk between the same two postures), `real reaches`,
        `optimize` (`optimize: true`; `note` says how many answers the optimiser changed),
        `human database` (the generation-0 ancestors, for an evolved snapshot) and, for a clustered
        snapshot, the `generated` point of its general reference. Points of kind `history` are the
        evolution's own record per generation: `distance_mm` is then the mean deviation of each
        primitive from its own human ancestor and `torque_cost` the primitives' mean cost (not a
        distance to other people). The ProMP peer (a Python program) and the sweep of
        `max_path_deviation_mm` (one evolution per band) are not computed by the service: they
        appear in the CLI report only (`evomotion report --peer promp=FILE`), as the plot notes.
        `answer` summarises the plot `answer`: the service's answer to `POST /generate` with the
        body `answer.request` (the centre of the conditions' box, every other field default).
        The first report of a snapshot takes a few seconds (one optimisation per held-out reach).
      responses:
        '200':
          description: The report.
          content:
            application/json:
              schema: { $ref: '#/components/schemas/SnapshotReport' }
        '400': { $ref: '#/components/responses/Problem' }
        '404': { $ref: '#/components/responses/Problem' }
        '422': { $ref: '#/components/responses/Problem' }
        '429':
          description: Too many requests are waiting for reports; retry after `Retry-After` seconds.
          headers:
            Retry-After:
              schema: { type: integer }
          content:
            application/problem+json:
              schema: { $ref: '#/components/schemas/Problem' }
        '500': { $ref: '#/components/responses/Problem' }
        '503': { $ref: '#/components/responses/Problem' }
  /snapshots/{id}/report/plots/{name}:
    parameters:
      - { $ref: '#/components/parameters/ReportSnapshotId' }
      - name: name
        in: path
        required: true
        example: costs
        description: >-
          `costs` (total and mean torque cost per generation, human drift; paper Fig. 4),
          `trajectories_A`, `trajectories_B` (joint angles over time to targets A and B; Fig. 6),
          `fingertip_paths` (top and side views; Fig. 7), `workspace` (top view of the conditions,
          cells and validation targets), `pareto` (torque cost against the hand's distance to people,
          a point per method, and the snapshot's history per generation; the numbers are the
          report's `pareto`; ProMP and the band sweep are in the CLI report only), `answer` (q, q̇,
          q̈ and τ against time of the answer to the report's `answer.request`). Another name is a
          404 listing these.
        schema: { type: string }
      - { $ref: '#/components/parameters/GridX' }
      - { $ref: '#/components/parameters/GridY' }
      - { $ref: '#/components/parameters/GridZ' }
    get:
      tags: [snapshots]
      operationId: getSnapshotReportPlot
      summary: One plot of a snapshot's report, as SVG (the snapshot against its general reference).
      responses:
        '200':
          description: The plot; its title is the `title` the report lists for it.
          content:
            image/svg+xml:
              schema: { type: string }
        '400': { $ref: '#/components/responses/Problem' }
        '404': { $ref: '#/components/responses/Problem' }
        '422': { $ref: '#/components/responses/Problem' }
        '429':
          description: Too many requests are waiting for reports; retry after `Retry-After` seconds.
          headers:
            Retry-After:
              schema: { type: integer }
          content:
            application/problem+json:
              schema: { $ref: '#/components/schemas/Problem' }
        '500': { $ref: '#/components/responses/Problem' }
        '503': { $ref: '#/components/responses/Problem' }
  /healthz:
    get:
      tags: [operations]
      operationId: healthz
      summary: Liveness.
      responses:
        '200':
          description: The process serves.
          content:
            application/json:
              schema: { $ref: '#/components/schemas/Health' }
  /readyz:
    get:
      tags: [operations]
      operationId: readyz
      summary: Readiness; ready once a snapshot is active.
      responses:
        '200':
          description: Ready.
          content:
            application/json:
              schema: { $ref: '#/components/schemas/Ready' }
        '503': { $ref: '#/components/responses/Problem' }
  /metrics:
    get:
      tags: [operations]
      operationId: metrics
      summary: Prometheus metrics.
      description: |
        `http_requests_total{method,route,status}`, `http_request_duration_seconds{method,route}`
        (histogram), `evomotion_jobs{state}`, `evomotion_active_snapshot{id}` (1 for the active
        one), `evomotion_snapshots`, `evomotion_batch_items_abandoned_total` (batch items left
        uncomputed because their request timed out or the client went away),
        `evomotion_store_up{backend}` (1 while the store answers),
        `evomotion_replica_active_snapshot{replica,id}` (1 for the snapshot this replica serves).
      responses:
        '200':
          description: Text exposition format 0.0.4.
          content:
            text/plain:
              schema: { type: string }
  /openapi.json:
    get:
      tags: [operations]
      operationId: openapi
      summary: This document, as JSON.
      responses:
        '200':
          description: The OpenAPI document.
          content:
            application/json:
              schema: { type: object }
components:
  securitySchemes:
    bearer:
      type: http
      scheme: bearer
  parameters:
    JobId:
      name: id
      in: path
      required: true
      schema: { type: string }
    SnapshotId:
      name: id
      in: path
      required: true
      schema: { type: string }
    ReportSnapshotId:
      name: id
      in: path
      required: true
      description: A stored snapshot's id (`GET /snapshots` lists them).
      example: default
      schema: { type: string }
    GridX:
      name: nx
      in: query
      required: false
      description: Validation grid cells along x (default 3).
      schema: { type: integer, minimum: 1, maximum: 8, default: 3 }
    GridY:
      name: ny
      in: query
      required: false
      description: Validation grid cells along y (default 3).
      schema: { type: integer, minimum: 1, maximum: 8, default: 3 }
    GridZ:
      name: nz
      in: query
      required: false
      description: Validation grid cells along z (default 2).
      schema: { type: integer, minimum: 1, maximum: 8, default: 2 }
  responses:
    Problem:
      description: A problem (RFC 9457).
      content:
        application/problem+json:
          schema: { $ref: '#/components/schemas/Problem' }
  headers:
    Vary:
      description: >-
        `accept` (the form depends on the request's `Accept`), and `accept-encoding` (the coding
        depends on its `Accept-Encoding`).
      schema: { type: string }
  schemas:
    Problem:
      type: object
      required: [type, title, status, detail]
      properties:
        type:
          type: string
          enum:
            - urn:evomotion:problem:not-found
            - urn:evomotion:problem:method-not-allowed
            - urn:evomotion:problem:malformed-body
            - urn:evomotion:problem:malformed-path
            - urn:evomotion:problem:unsupported-media-type
            - urn:evomotion:problem:body-too-large
            - urn:evomotion:problem:invalid-request
            - urn:evomotion:problem:generation-failed
            - urn:evomotion:problem:velocity-limit-exceeded
            - urn:evomotion:problem:invalid-snapshot
            - urn:evomotion:problem:snapshot-conflict
            - urn:evomotion:problem:job-finished
            - urn:evomotion:problem:queue-full
            - urn:evomotion:problem:unauthorized
            - urn:evomotion:problem:forbidden
            - urn:evomotion:problem:not-ready
            - urn:evomotion:problem:timeout
            - urn:evomotion:problem:shutting-down
            - urn:evomotion:problem:store-unavailable
            - urn:evomotion:problem:internal
            - urn:evomotion:problem:malformed-request
            - urn:evomotion:problem:uri-too-long
            - urn:evomotion:problem:headers-too-large
            - urn:evomotion:problem:insufficient-storage
            - urn:evomotion:problem:read-only
            - urn:evomotion:problem:overloaded
            - urn:evomotion:problem:not-implemented
            - urn:evomotion:problem:not-acceptable
        title: { type: string }
        status: { type: integer, minimum: 400, maximum: 599 }
        detail: { type: string, description: What went wrong and what to do about it. }
        instance: { type: string }
        joint:
          type: string
          description: >-
            With `velocity-limit-exceeded` (422 of `POST /generate`): the joint whose URDF velocity
            limit every motion of the request's duration exceeds.
        peak_velocity:
          type: number
          description: With `velocity-limit-exceeded`, the joint's peak speed in the most conservative synthesis, rad/s.
        velocity_limit:
          type: number
          description: With `velocity-limit-exceeded`, the joint's URDF velocity limit, rad/s.
        shortest_duration:
          type: number
          nullable: true
          description: >-
            With `velocity-limit-exceeded`: the shortest duration (to 10 ms), seconds, at which the
            same request is answered within every velocity limit; null when none up to 10 s is.
      additionalProperties: true
    Vector3:
      type: array
      items: { type: number }
      minItems: 3
      maxItems: 3
    JointVector:
      type: array
      description: One value per joint, base to tip.
      items: { type: number }
    GenerateRequest:
      type: object
      additionalProperties: false
      required: [target]
      properties:
        target:
          allOf: [{ $ref: '#/components/schemas/Vector3' }]
          description: Reach target, metres, robot base frame.
        duration:
          type: number
          nullable: true
          description: >-
            Time horizon T, seconds, allowed 0.2 to 10 (checked by the generator, so a batch item out
            of range gets its own problem); default the weighted mean of the selected primitives'.
        rate_hz:
          type: number
          nullable: true
          description: >-
            Output rate, hertz, allowed 1 to 1000 (default 100); duration × rate_hz + 1 must not exceed
            10001 points.
        start:
          type: object
          nullable: true
          additionalProperties: false
          required: [positions]
          description: Start state; default the database's rest posture at rest.
          properties:
            positions: { $ref: '#/components/schemas/JointVector' }
            velocities:
              type: array
              nullable: true
              items: { type: number }
        end_velocities:
          type: array
          nullable: true
          items: { type: number }
          description: Joint velocities at T, rad/s; default zero.
        optimize:
          type: boolean
          description: >-
            Run the torque-aware correction on this motion (about 10 ms), its fingertip held
            within `max_path_deviation_mm` of the synthesised motion's; default false. The optimised
            motion is returned only when it is feasible, inside the band, no costlier and no rougher
            than the primitives; otherwise the synthesised one, with `provenance.optimization_note`.
        max_path_deviation_mm:
          type: number
          nullable: true
          description: >-
            With `optimize`: the band (mm) the optimised fingertip path stays within, as
            chord-removed RMS distance to the synthesised motion's; default 3.4 times the
            database's length scale (its people's reaching space over the default robot's, to a
            power of two): 3.4 on the default robot, 6.8 on an arm twice its size; allowed above 0 and at most
            1000 (else 422, or a per-item problem in `POST /generate/batch`, like the other
            ranges of this schema). Ignored without `optimize`.
        synthesis:
          type: string
          enum: [conditioned, eq5]
          description: >-
            How the path is drawn from the selected primitives' principal components: `conditioned`
            (default) uses every component as a Gaussian prior and meets the boundary conditions with
            the coefficients of least prior-weighted norm; `eq5` is the paper's exact solve with three
            components and an offset.
    TrajectoryPoint:
      type: object
      required: [time_from_start, positions, velocities, accelerations, effort]
      properties:
        time_from_start: { type: number, description: seconds }
        positions: { $ref: '#/components/schemas/JointVector' }
        velocities: { $ref: '#/components/schemas/JointVector' }
        accelerations: { $ref: '#/components/schemas/JointVector' }
        effort: { $ref: '#/components/schemas/JointVector' }
    SnapshotRef:
      type: object
      required: [id, checksum]
      properties:
        id: { type: string }
        checksum: { type: string, description: 'sha256:<hex>' }
    GenerateResponse:
      type: object
      required: [snapshot, joint_names, points, measures, provenance, support]
      properties:
        snapshot: { $ref: '#/components/schemas/SnapshotRef' }
        joint_names:
          type: array
          items: { type: string }
        points:
          type: array
          items: { $ref: '#/components/schemas/TrajectoryPoint' }
        measures:
          type: object
          required: [reach_error, torque_cost, peak_effort, effort_limit_exceeded, exceeded_joints, squared_jerk_cost, duration]
          properties:
            reach_error: { type: number, description: metres }
            torque_cost: { type: number, description: ½∫‖τ‖²dt }
            peak_effort: { $ref: '#/components/schemas/JointVector' }
            effort_limit_exceeded: { type: boolean }
            exceeded_joints:
              type: array
              items: { type: string }
            squared_jerk_cost: { type: number }
            duration: { type: number, description: seconds }
        provenance:
          type: object
          required: [structure, primitives, pcs_used, optimized]
          properties:
            structure: { type: string }
            primitives:
              type: array
              items: { type: string }
            cell:
              type: array
              nullable: true
              items: { type: integer }
            pcs_used:
              type: array
              items: { type: integer }
            synthesis:
              type: string
              enum: [conditioned, eq5]
              description: The synthesis mode that drew the path.
            limit_corrected_joints:
              type: array
              items: { type: string }
              description: >-
                Present when a joint's synthesised path left its limits even at its most
                conservative solve and was corrected inside them (the smallest smooth change with
                the same boundary conditions, 1 mrad inside the limits away from the ends): the
                names of those joints.
            optimized: { type: boolean }
            optimization_note:
              type: string
              description: >-
                Present when `optimize` was asked for and the synthesised motion is returned
                instead: why (no optimum inside the hand band, no feasible optimum, a costlier or
                rougher optimum, or limits left between knots).
            path_deviation_mm:
              type: number
              description: >-
                Present when the optimiser's motion is returned: the chord-removed RMS distance of
                its fingertip path to the synthesised motion's, mm (within `max_path_deviation_mm`).
            optimization_jerk_penalty:
              type: number
              description: >-
                Present when the optimiser's motion is returned: the weight γ of the correction's
                jerk term ½γ∫‖q⃛‖²dt, (N·m·s³/rad)². The correction is tried with γ = 1e-5, then
                3e-5, then 1e-4 (on the default robot; on another, times the square root of its
                reaches' torque cost over the default robot's, to the nearest power of two), and
                the first whose motion is as smooth as the primitives (acceleration roughness and
                derivative agreement) is returned.
            hand_from_ancestors:
              type: boolean
              description: >-
                Present (true) when the fingertip follows the hand path of the selected primitives'
                human ancestors and the arm the evolved primitives' redundancy: the answers of a
                database evolved by `evomotion evolve --operator redundancy` (the shipped
                `keep_hand.json` and `hand_blend.json`; of a database evolved by another operator,
                the hand path of the primitives they were evolved from). The same plan (neighbours, start, final posture, duration) is
                solved on the ancestors' motions, and each knot of the evolved synthesis is moved
                by the least joint change that puts its fingertip on that path (within
                micrometres; the ends and their velocities as the request asks). Absent otherwise.
            hand_note:
              type: string
              description: >-
                Present when the selection follows its ancestors' hand but this answer could not
                follow the path of their first attempt (the followed motion left a limit or was
                rougher than the primitives): why, and which motion is returned. First the evolved
                arm on the hand path of the ancestors' own motion (their database's answer, which
                its ladder kept inside the limits and smooth; then `hand_from_ancestors` is
                true), else the ancestors' own motion, else the evolved synthesis when that is
                refused too.
        support:
          type: object
          required: [out_of_support, nearest_condition_distance]
          properties:
            out_of_support: { type: boolean }
            nearest_condition_distance: { type: number, description: metres }
    BatchRequest:
      type: object
      additionalProperties: false
      required: [requests]
      properties:
        requests:
          type: array
          minItems: 1
          maxItems: 256
          items: { $ref: '#/components/schemas/GenerateRequest' }
    BatchResponse:
      type: object
      required: [results]
      properties:
        results:
          type: array
          items:
            oneOf:
              - type: object
                additionalProperties: false
                required: [ok]
                properties:
                  ok: { $ref: '#/components/schemas/GenerateResponse' }
              - type: object
                additionalProperties: false
                required: [error]
                properties:
                  error: { $ref: '#/components/schemas/Problem' }
    EvolveRequest:
      type: object
      additionalProperties: false
      properties:
        from: { type: string, nullable: true, description: Snapshot id; default the active one. }
        generations:
          type: integer
          nullable: true
          minimum: 1
          maximum: 1000
          description: >-
            Default 6. A service started with `--max-generations N` answers 422 above N (and
            defaults to N when N is smaller than 6).
        structure:
          type: string
          nullable: true
          description: Restructure first, e.g. `general:6`, `clustered:3x2x1:3`, `type1`, `type2`; default keep.
        seed:
          type: integer
          nullable: true
          minimum: 0
          description: >-
            Optional, and has no effect on the result: it is only recorded in the job's request
            and in the evolved snapshot's evolution parameters (default 0). The genetic operator is
            a deterministic local optimisation and draws no random numbers, so two jobs that differ
            only in their seed evolve the same primitives. Accepted so that clients that send it
            keep working.
        tolerance:
          type: number
          nullable: true
          minimum: 0
          maximum: 1
          description: Stop when a generation improves the total cost by less than this fraction; default 1e-4.
        max_path_deviation_mm:
          type: number
          nullable: true
          exclusiveMinimum: true
          minimum: 0
          maximum: 1000
          description: >-
            The human anchor (mm; default the operator's, 20 for `line`, 3 for `polish` and 1 for
            `redundancy`, times the source database's length scale, its people's
            reaching space over the default robot's to a power of two: 1 on the default robot, 2
            on the Panda, UR5 and iiwa, 0.5 on iCub; the job's `request` records the band in mm):
            each offspring (the PCA operator, then the
            torque-aware correction of its motion) is held near its human ancestor's fingertip
            path, and replaces its parent only if that path stays within this chord-removed RMS
            distance, besides being feasible and cheaper.
        operator:
          type: string
          nullable: true
          enum: [line, polish, redundancy, null]
          description: >-
            The genetic operator, as `evomotion evolve --operator` takes it; default `line`.
            `line`: the selection's PCA line, then the evolution's torque-aware correction (the
            paper's operator, how `default.json` is made). `polish`: the request's correction of
            each primitive, anchored to its human ancestor's fingertip path within the band (at
            its defaults). `redundancy`: the request's correction of the arm's redundancy alone,
            within 1 mm (times the length scale) of the ancestor's hand; the offspring are marked
            `hand_from_ancestor`, and the evolved snapshot's answers follow their human
            ancestors' hand path (`provenance.hand_from_ancestors`), as `keep_hand.json`'s do.
            Of a database holding another operator's offspring (such as `default`), each
            offspring keeps its parent's hand instead (see `hand_blend`). Another name is refused
            with 422.
        hand_blend:
          type: number
          nullable: true
          minimum: 0
          maximum: 1
          description: >-
            With `operator: redundancy` only (422 otherwise, and outside 0 to 1): before the first
            generation, every primitive that evolved its hand path by another operator is moved
            to (1 − hand_blend)·its human ancestor + hand_blend·itself (joint samples), so that
            the hand the offspring keep, and their answers follow, lies between the people's (0)
            and that evolution's (1, as when absent). `{"from": "default", "operator":
            "redundancy", "hand_blend": 0.6}` is how the shipped `hand_blend.json` is made.
        activate: { type: boolean, nullable: true, description: Activate the result on success; default false. }
    GenerationRow:
      type: object
      required: [generation, total_cost, mean_cost, survivors, human_drift]
      properties:
        generation: { type: integer }
        total_cost: { type: number }
        mean_cost: { type: number }
        survivors: { type: integer }
        human_drift: { type: number, description: RMS joint distance to the human originals, rad }
        mean_path_deviation_mm:
          type: number
          description: Mean chord-removed RMS fingertip distance to the human originals, mm (absent in runs recorded before it existed)
    Job:
      type: object
      required: [id, state, created_at, request, progress, history, activated, cancel_requested]
      properties:
        id: { type: string }
        state:
          type: string
          enum: [queued, running, succeeded, failed, cancelled, interrupted]
        created_at: { type: string }
        started_at: { type: string, nullable: true }
        finished_at: { type: string, nullable: true }
        request:
          type: object
          required: [from, generations, seed, tolerance, activate]
          properties:
            from: { type: string }
            generations: { type: integer }
            structure: { type: string, nullable: true }
            seed:
              type: integer
              description: The request's seed, 0 when it sent none; recorded only, it has no effect on the result.
            tolerance: { type: number }
            max_path_deviation_mm: { type: number, nullable: true }
            operator:
              type: string
              enum: [polish, redundancy]
              description: The genetic operator; absent for the default, `line`.
            hand_blend:
              type: number
              description: The redundancy operator's hand blend; absent when not asked.
            activate: { type: boolean }
        progress:
          type: object
          required: [generation, generations, offspring_done, offspring_total, fraction]
          properties:
            generation: { type: integer }
            generations: { type: integer }
            offspring_done: { type: integer }
            offspring_total: { type: integer }
            fraction: { type: number, minimum: 0, maximum: 1 }
        history:
          type: array
          items: { $ref: '#/components/schemas/GenerationRow' }
        snapshot_id: { type: string, nullable: true, description: The evolved snapshot, once succeeded. }
        activated: { type: boolean }
        error: { type: string, nullable: true }
        cancel_requested: { type: boolean }
    JobList:
      type: object
      required: [jobs]
      properties:
        jobs:
          type: array
          items: { $ref: '#/components/schemas/Job' }
    SnapshotInfo:
      type: object
      required: [id, created_at, checksum, structure, primitives, size_bytes, active]
      properties:
        id: { type: string }
        created_at: { type: string }
        parent_id: { type: string, nullable: true }
        checksum: { type: string }
        structure: { type: string }
        primitives: { type: integer }
        size_bytes: { type: integer }
        active: { type: boolean }
    ActivationHistory:
      type: object
      required: [store, active_id, activations]
      properties:
        store:
          type: string
          enum: [directory, postgres]
          description: Where the history is kept (`--store`).
        active_id:
          type: string
          nullable: true
          description: The snapshot this replica serves now (null when none is active).
        activations:
          type: array
          description: Newest first.
          items: { $ref: '#/components/schemas/Activation' }
    Activation:
      type: object
      required: [seq, snapshot_id, checksum, activated_at, activated_by]
      properties:
        seq: { type: integer, minimum: 1, description: Position in the history; higher is newer. }
        snapshot_id: { type: string }
        checksum: { type: string, nullable: true, description: The activated snapshot's checksum. }
        activated_at: { type: string, format: date-time, description: 'RFC 3339 UTC, milliseconds.' }
        activated_by:
          type: string
          nullable: true
          description: |
            Who activated: the replica's name on PostgreSQL (as `/readyz` `store.replica` shows);
            `http`, `start` or `job <id>` on the directory store.
    SnapshotDetail:
      allOf:
        - { $ref: '#/components/schemas/SnapshotInfo' }
        - type: object
          required: [description, summary]
          properties:
            description: { type: string }
            summary: { type: object }
    SnapshotList:
      type: object
      required: [snapshots]
      properties:
        snapshots:
          type: array
          items: { $ref: '#/components/schemas/SnapshotInfo' }
    StructureRow:
      type: object
      additionalProperties: false
      required: [label, structure, snapshot_id, primitives, bytes, generations, database_cost, answered, failed,
                 reference_unanswered, torque_cost, similarity_rms, squared_jerk_cost, reach_error, max_reach_error, loso_rms,
                 loso_rms_min_jerk]
      properties:
        label: { type: string }
        structure: { type: string, description: 'e.g. `general:6`, `clustered:3x2x1:3`' }
        snapshot_id: { type: string }
        primitives: { type: integer, minimum: 0 }
        bytes: { type: integer, minimum: 0, description: size of the snapshot file }
        generations: { type: integer, minimum: 0, description: generations evolved (last history row) }
        database_cost: { type: number, description: 'Σ of the primitives'' torque costs, N²·m²·s' }
        answered: { type: integer, minimum: 0, description: validation targets answered }
        failed: { type: integer, minimum: 0, description: validation targets the reference answered and this did not }
        reference_unanswered: { type: integer, minimum: 0, description: 'validation targets the reference did not answer: neither answered nor failed, in no mean (a general snapshot is its own reference: the targets it cannot answer)' }
        torque_cost: { type: number, description: 'mean ½∫‖τ‖²dt of the motions, N²·m²·s' }
        similarity_rms: { type: number, description: mean RMS joint distance to the reference's motions, rad }
        squared_jerk_cost: { type: number, description: 'mean ∫‖q⃛‖²dt, rad²/s⁵' }
        reach_error: { type: number, description: mean, metres }
        max_reach_error: { type: number, description: largest, metres }
        loso_rms:
          type: number
          nullable: true
          description: leave-one-subject-out mean RMS joint distance to the real reaches, rad
        loso_rms_min_jerk:
          type: number
          nullable: true
          description: the same for minimum-jerk motions between the same postures (baseline), rad
    SnapshotReport:
      type: object
      additionalProperties: false
      required: [snapshot_id, checksum, row, similarity_reference, validation, target_a, target_b, history,
                 evolution_params, plots, pareto, answer]
      properties:
        snapshot_id: { type: string }
        checksum: { type: string }
        row: { $ref: '#/components/schemas/StructureRow' }
        similarity_reference:
          type: object
          additionalProperties: false
          required: [kind, structure, primitives, description]
          properties:
            kind:
              type: string
              enum: [self, restructured]
              description: the snapshot itself (general) or its primitives restructured as general
            structure: { type: string }
            primitives: { type: integer, minimum: 0 }
            description: { type: string }
        validation:
          type: object
          additionalProperties: false
          required: [grid, box_min, box_max, targets, duration, rate_hz, start]
          properties:
            grid:
              type: array
              items: { type: integer, minimum: 1, maximum: 8 }
              minItems: 3
              maxItems: 3
            box_min: { $ref: '#/components/schemas/Vector3' }
            box_max: { $ref: '#/components/schemas/Vector3' }
            targets:
              type: array
              items: { $ref: '#/components/schemas/Vector3' }
            duration: { type: number, description: seconds }
            rate_hz: { type: number }
            start: { $ref: '#/components/schemas/JointVector' }
        target_a: { $ref: '#/components/schemas/Vector3' }
        target_b: { $ref: '#/components/schemas/Vector3' }
        history:
          type: array
          description: The evolution's per-generation history (paper Fig. 4); empty when not evolved.
          items: { $ref: '#/components/schemas/GenerationRow' }
        evolution_params: { type: object, nullable: true }
        plots:
          type: array
          items:
            type: object
            additionalProperties: false
            required: [name, title, url]
            properties:
              name:
                type: string
                enum: [costs, trajectories_A, trajectories_B, fingertip_paths, workspace, pareto, answer]
              title: { type: string }
              url: { type: string }
        pareto:
          type: array
          description: The points of the plot `pareto` (see the route's description).
          items: { $ref: '#/components/schemas/ParetoPoint' }
        answer: { $ref: '#/components/schemas/AnswerSummary' }
    ParetoPoint:
      type: object
      additionalProperties: false
      required: [method, structure, kind, distance_mm, torque_cost, n]
      properties:
        method:
          type: string
          description: >-
            `generated`, `quintic`, `real reaches`, `optimize`, `human database` (kind `loso`), or
            `generation G` (kind `history`); in the CLI report also a peer's name and the sweep's
            `band B mm` / `no band`.
        structure: { type: string, description: the database it is of, with its structure }
        kind:
          type: string
          enum: [loso, sweep, history]
          description: >-
            `loso` and `sweep`: distance to the held-out person's real reach; `history`: each
            primitive's distance to its own human ancestor.
        distance_mm: { type: number, minimum: 0, description: mean chord-removed RMS fingertip distance, mm }
        torque_cost: { type: number, minimum: 0, description: mean ½∫‖τ‖²dt, N²·m²·s }
        n: { type: integer, minimum: 0, description: reaches (primitives for `history`) }
        band_mm: { type: number, description: the band of a sweep point, mm (absent for no band) }
        generation: { type: integer, minimum: 0 }
        note: { type: string }
    AnswerSummary:
      type: object
      additionalProperties: false
      required: [request, target, points, duration, torque_cost, acceleration_roughness, peak_acceleration,
                 peak_effort]
      properties:
        request:
          type: object
          description: The body of `POST /generate` that gives this answer from the snapshot.
        target: { $ref: '#/components/schemas/Vector3' }
        points: { type: integer, minimum: 1 }
        duration: { type: number, description: seconds }
        torque_cost: { type: number, description: ½∫‖τ‖²dt over the output samples, N²·m²·s }
        acceleration_roughness:
          type: number
          description: of the output samples at 100 Hz (the bound every primitive meets is 0.20)
        peak_acceleration: { type: number, description: largest |q̈|, rad/s² }
        peak_effort: { type: number, description: largest |τ|, N·m }
    Health:
      type: object
      required: [status]
      properties:
        status: { type: string, enum: [ok] }
    Ready:
      type: object
      required: [status, snapshot]
      properties:
        status:
          type: string
          enum: [ready, degraded]
          description: |
            `degraded` on a PostgreSQL store that is unreachable: `/generate` answers from the
            snapshot in memory; admin routes answer 503 `store-unavailable` until it returns.
        snapshot: { $ref: '#/components/schemas/SnapshotRef' }
        store:
          type: object
          description: The store (`--store`); present on a PostgreSQL store.
          required: [backend, healthy, replica]
          properties:
            backend: { type: string, enum: [postgres] }
            healthy: { type: boolean }
            replica: { type: string, description: This replica's name (the owner of the jobs it runs). }
