openapi: 3.1.0
info:
  title: ontime
  summary: 'The ontime fleet supervision service: REST and WebSocket API, workers, alerts, history.'
  description: 'Fleet supervision for four-mecanum-wheel fab transport robots: checks each mission''s
    plan against the motion limits, runs the robots, predicts lateness from the compensable-delay margin
    and re-plans to recover it. Times are sim seconds since a mission''s start (`*_s`) and ISO 8601 UTC
    (`*_at`, `time`). WebSocket streams: /ws/telemetry and /ws/alerts (see docs/streams.md).'
  version: 0.1.0
paths:
  /robots:
    get:
      tags:
      - robots
      summary: Every robot's live state
      operationId: list_robots
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                items:
                  $ref: '#/components/schemas/RobotPublic'
                type: array
                title: Response List Robots
        '421':
          description: The Host header is not a name this service answers to (see --allow-host).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Host ''evil.example:8000'' is not a name this service answers to: it answers
                  only to this machine''s loopback names, its --host and the names given with --allow-host,
                  so that a page on another site cannot reach it through DNS rebinding. If this is the
                  service''s own name, start it with --allow-host evil.example (or ONTIME_ALLOW_HOST,
                  comma-separated).'
      security:
      - {}
      - HTTPBearer: []
    post:
      tags:
      - robots
      summary: 'Add a robot: simulated, or a VDA 5050 vehicle over MQTT'
      operationId: create_robot
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/RobotCreate'
        required: true
      responses:
        '201':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/RobotPublic'
        '400':
          description: The body is not text in UTF-8.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'The body is not JSON text in UTF-8: send a JSON object.'
        '403':
          description: The Origin header names another site (see --allow-origin).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Origin ''https://evil.example'' is not this service''s own: writes and streams
                  are refused from other sites. Start the service with --allow-origin https://evil.example
                  to allow it.'
        '409':
          description: A robot has this id already, or another robot is this VDA 5050 vehicle.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: Robot 'amr-1' already exists.
        '413':
          description: The body is over 1024 KiB.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'The request body is over 1024 KiB (1048576 bytes): split the mission or send
                  fewer waypoints.'
        '415':
          description: The body is not declared JSON.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'This write needs the header ''Content-Type: application/json'' (got ''application/x-www-form-urlencoded'');
                  send ''{}'' when there is nothing in the body.'
        '421':
          description: The Host header is not a name this service answers to (see --allow-host).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Host ''evil.example:8000'' is not a name this service answers to: it answers
                  only to this machine''s loopback names, its --host and the names given with --allow-host,
                  so that a page on another site cannot reach it through DNS rebinding. If this is the
                  service''s own name, start it with --allow-host evil.example (or ONTIME_ALLOW_HOST,
                  comma-separated).'
        '422':
          description: A field is invalid; each error names it in `loc` and says why in `msg`.
          content:
            application/json:
              example:
                detail:
                - type: infeasible_leg
                  loc:
                  - body
                  - waypoints
                  - 1
                  - duration_s
                  msg: leg 2 needs at least 50.97 s at the recommended limits; 45 s was planned
                  input: 45
                  ctx:
                    leg: 2
                    t_min_s: 50.97
      security:
      - {}
      - HTTPBearer: []
  /robots/{robot_id}:
    get:
      tags:
      - robots
      summary: One robot's live state
      operationId: get_robot
      parameters:
      - name: robot_id
        in: path
        required: true
        schema:
          type: string
          minLength: 1
          maxLength: 64
          examples:
          - amr-1
          title: Robot Id
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/RobotPublic'
        '404':
          description: No robot has this id.
          content:
            application/json:
              example:
                detail: There is no robot 'amr-9'.
              schema:
                $ref: '#/components/schemas/Problem'
        '421':
          description: The Host header is not a name this service answers to (see --allow-host).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Host ''evil.example:8000'' is not a name this service answers to: it answers
                  only to this machine''s loopback names, its --host and the names given with --allow-host,
                  so that a page on another site cannot reach it through DNS rebinding. If this is the
                  service''s own name, start it with --allow-host evil.example (or ONTIME_ALLOW_HOST,
                  comma-separated).'
        '422':
          description: Validation Error
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HTTPValidationError'
      security:
      - {}
      - HTTPBearer: []
    delete:
      tags:
      - robots
      summary: Remove an idle robot
      operationId: delete_robot
      security:
      - {}
      - HTTPBearer: []
      parameters:
      - name: robot_id
        in: path
        required: true
        schema:
          type: string
          minLength: 1
          maxLength: 64
          examples:
          - amr-1
          title: Robot Id
      responses:
        '204':
          description: Successful Response
        '403':
          description: The Origin header names another site (see --allow-origin).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Origin ''https://evil.example'' is not this service''s own: writes and streams
                  are refused from other sites. Start the service with --allow-origin https://evil.example
                  to allow it.'
        '404':
          description: No robot has this id.
          content:
            application/json:
              example:
                detail: There is no robot 'amr-9'.
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: The robot has a mission running or queued.
          content:
            application/json:
              example:
                detail: 'Robot ''amr-1'' has mission ''m-3f2a9c1b7d40'' running or queued: cancel its
                  missions before removing it.'
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: The body is over 1024 KiB.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'The request body is over 1024 KiB (1048576 bytes): split the mission or send
                  fewer waypoints.'
        '421':
          description: The Host header is not a name this service answers to (see --allow-host).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Host ''evil.example:8000'' is not a name this service answers to: it answers
                  only to this machine''s loopback names, its --host and the names given with --allow-host,
                  so that a page on another site cannot reach it through DNS rebinding. If this is the
                  service''s own name, start it with --allow-host evil.example (or ONTIME_ALLOW_HOST,
                  comma-separated).'
        '422':
          description: Validation Error
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HTTPValidationError'
  /missions:
    post:
      tags:
      - missions
      summary: 'Check a mission''s plan and queue it on its robot (or try it: dry_run)'
      description: 'The mission starts from the robot''s pose, or where its last queued mission ends.
        Every leg must be feasible at the recommended limits; a 422 names each bad leg and its minimum
        time. Without `robot_id`, ontime considers every robot (idle or with a queue) from where its queue
        ends, and chooses the lowest predicted lateness, then the lowest P(late), then the earliest predicted
        start, then the lowest id (without `due_at`, the deadline is the same on every robot: the earliest
        predicted start any of them gives, plus the legs'' durations); `dispatch` says which robots it
        considered and why this one (a 422 says why each robot cannot take it). The answer carries the
        mission''s `forecast`. With `dry_run=true`, the same checks and the same answer (200), with nothing
        stored, queued, streamed or alerted. With an `Idempotency-Key`, a retry with the same body returns
        the same mission, and the same key with another body is a 409 (a dry run neither uses nor checks
        the key).'
      operationId: create_mission
      security:
      - {}
      - HTTPBearer: []
      parameters:
      - name: dry_run
        in: query
        required: false
        schema:
          type: boolean
          description: 'check, plan and forecast only: store, queue and publish nothing'
          default: false
          title: Dry Run
        description: 'check, plan and forecast only: store, queue and publish nothing'
      - name: Idempotency-Key
        in: header
        required: false
        schema:
          anyOf:
          - type: string
            minLength: 1
            maxLength: 200
          - type: 'null'
          description: 'A client-chosen key: retries with it never create a second mission.'
          examples:
          - mes-4711
          title: Idempotency-Key
        description: 'A client-chosen key: retries with it never create a second mission.'
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/MissionCreate'
      responses:
        '200':
          description: 'dry_run=true: what the 201 would say; nothing was stored'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/MissionWhatIf'
        '201':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/MissionCreated'
        '400':
          description: The body is not text in UTF-8.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'The body is not JSON text in UTF-8: send a JSON object.'
        '403':
          description: The Origin header names another site (see --allow-origin).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Origin ''https://evil.example'' is not this service''s own: writes and streams
                  are refused from other sites. Start the service with --allow-origin https://evil.example
                  to allow it.'
        '404':
          description: The robot does not exist.
          content:
            application/json:
              example:
                detail: There is no robot 'amr-9'.
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: The Idempotency-Key was used with another body.
          content:
            application/json:
              example:
                detail: 'Idempotency-Key ''mes-4711'' was already used with another body (mission ''m-3f2a9c1b7d40''):
                  use a new key for a new mission.'
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: The body is over 1024 KiB.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'The request body is over 1024 KiB (1048576 bytes): split the mission or send
                  fewer waypoints.'
        '415':
          description: The body is not declared JSON.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'This write needs the header ''Content-Type: application/json'' (got ''application/x-www-form-urlencoded'');
                  send ''{}'' when there is nothing in the body.'
        '421':
          description: The Host header is not a name this service answers to (see --allow-host).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Host ''evil.example:8000'' is not a name this service answers to: it answers
                  only to this machine''s loopback names, its --host and the names given with --allow-host,
                  so that a page on another site cannot reach it through DNS rebinding. If this is the
                  service''s own name, start it with --allow-host evil.example (or ONTIME_ALLOW_HOST,
                  comma-separated).'
        '422':
          description: A field is invalid; each error names it in `loc` and says why in `msg`.
          content:
            application/json:
              example:
                detail:
                - type: infeasible_leg
                  loc:
                  - body
                  - waypoints
                  - 1
                  - duration_s
                  msg: leg 2 needs at least 50.97 s at the recommended limits; 45 s was planned
                  input: 45
                  ctx:
                    leg: 2
                    t_min_s: 50.97
    get:
      tags:
      - missions
      summary: Missions, newest first, filtered and paged
      description: 'With `Accept: text/csv`, the page as CSV (one row per mission, a header row); the
        next page''s cursor is then in the `X-Next-Cursor` header.'
      operationId: list_missions
      parameters:
      - name: robot_id
        in: query
        required: false
        schema:
          anyOf:
          - type: string
            maxLength: 64
          - type: 'null'
          examples:
          - amr-1
          title: Robot Id
      - name: status
        in: query
        required: false
        schema:
          anyOf:
          - enum:
            - queued
            - running
            - completed
            - cancelled
            - failed
            - interrupted
            type: string
          - type: 'null'
          title: Status
      - name: since
        in: query
        required: false
        schema:
          anyOf:
          - type: string
            pattern: ^((19[7-9][0-9]|2[0-9]{3})-((0[13578]|1[02])-(0[1-9]|[12][0-9]|3[01])|(0[469]|11)-(0[1-9]|[12][0-9]|30)|02-(0[1-9]|1[0-9]|2[0-8]))|(19(7[26]|8[048]|9[26])|2[0-9](0[48]|[2468][048]|[13579][26])|2[048]00)-02-29)[T
              ]([01][0-9]|2[0-3]):[0-5][0-9](:[0-5][0-9](\.[0-9]{1,6})?)?(Z|[+-]([01][0-9]|2[0-3]):[0-5][0-9])?$
          - type: 'null'
          description: created at or after (ISO 8601; UTC if no offset), from year 1970 up to 2999 as
            written
          title: Since
        description: created at or after (ISO 8601; UTC if no offset), from year 1970 up to 2999 as written
      - name: limit
        in: query
        required: false
        schema:
          type: integer
          maximum: 500
          minimum: 1
          default: 50
          title: Limit
      - name: cursor
        in: query
        required: false
        schema:
          anyOf:
          - type: string
          - type: 'null'
          description: '`next_cursor` of the previous page'
          pattern: ^(0|[1-9][0-9]{0,17})$
          title: Cursor
        description: '`next_cursor` of the previous page'
      responses:
        '200':
          description: 'JSON, or with `Accept: text/csv` the same as CSV with a header row.'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/MissionPage'
            text/csv:
              schema:
                type: string
              example: 'id,robot_id,status,policy,created_at,start_at,due_at,deadline_at,predicted_start_at,predicted_end_at,started_at,ended_at,deadline_s,margin_s,predicted_lateness_s,lateness_s,causes,reason

                m-3f2a9c1b7d40,amr-1,completed,asap,...

                '
        '421':
          description: The Host header is not a name this service answers to (see --allow-host).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Host ''evil.example:8000'' is not a name this service answers to: it answers
                  only to this machine''s loopback names, its --host and the names given with --allow-host,
                  so that a page on another site cannot reach it through DNS rebinding. If this is the
                  service''s own name, start it with --allow-host evil.example (or ONTIME_ALLOW_HOST,
                  comma-separated).'
        '422':
          description: A field is invalid; each error names it in `loc` and says why in `msg`.
          content:
            application/json:
              example:
                detail:
                - type: infeasible_leg
                  loc:
                  - body
                  - waypoints
                  - 1
                  - duration_s
                  msg: leg 2 needs at least 50.97 s at the recommended limits; 45 s was planned
                  input: 45
                  ctx:
                    leg: 2
                    t_min_s: 50.97
      security:
      - {}
      - HTTPBearer: []
  /missions/{mission_id}:
    get:
      tags:
      - missions
      summary: 'A mission: legs planned vs actual, lateness, events and its forecast'
      description: 'A queued or running mission carries `forecast`: P(late) and the lateness quantiles
        of what remains of it (running: from where its robot is; queued: behind the draws of the missions
        ahead of it on its robot). The draws are seeded by the mission''s id: the same state gives the
        same forecast. Null once ended.'
      operationId: get_mission
      parameters:
      - name: mission_id
        in: path
        required: true
        schema:
          type: string
          minLength: 1
          maxLength: 64
          examples:
          - m-3f2a9c1b7d40
          title: Mission Id
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/MissionDetail'
        '404':
          description: No mission has this id.
          content:
            application/json:
              example:
                detail: There is no mission 'm-000000000000'.
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: The stored mission cannot be shown (the service log says why).
          content:
            application/json:
              example:
                detail: Mission 'm-3f2a9c1b7d40' is stored in a form this version cannot show; the service
                  log has the details.
              schema:
                $ref: '#/components/schemas/Problem'
        '421':
          description: The Host header is not a name this service answers to (see --allow-host).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Host ''evil.example:8000'' is not a name this service answers to: it answers
                  only to this machine''s loopback names, its --host and the names given with --allow-host,
                  so that a page on another site cannot reach it through DNS rebinding. If this is the
                  service''s own name, start it with --allow-host evil.example (or ONTIME_ALLOW_HOST,
                  comma-separated).'
        '422':
          description: Validation Error
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HTTPValidationError'
      security:
      - {}
      - HTTPBearer: []
  /missions/{mission_id}/trace:
    get:
      tags:
      - missions
      summary: 'A mission''s stored samples: pose, speed, v_ref and margin (Fig. 5 and 7)'
      description: 'Running or ended, at the history rate (2 Hz of sim time, and at every event). With
        `Accept: text/csv`, the same as CSV.'
      operationId: get_mission_trace
      parameters:
      - name: mission_id
        in: path
        required: true
        schema:
          type: string
          minLength: 1
          maxLength: 64
          examples:
          - m-3f2a9c1b7d40
          title: Mission Id
      responses:
        '200':
          description: 'JSON, or with `Accept: text/csv` the same as CSV with a header row.'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/MissionTrace'
            text/csv:
              schema:
                type: string
              example: 't_s,time,x,y,theta,speed_mps,v_ref_mps,margin_s,lateness_s,mode,leg

                0.0,...

                '
        '404':
          description: No mission has this id.
          content:
            application/json:
              example:
                detail: There is no mission 'm-000000000000'.
              schema:
                $ref: '#/components/schemas/Problem'
        '421':
          description: The Host header is not a name this service answers to (see --allow-host).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Host ''evil.example:8000'' is not a name this service answers to: it answers
                  only to this machine''s loopback names, its --host and the names given with --allow-host,
                  so that a page on another site cannot reach it through DNS rebinding. If this is the
                  service''s own name, start it with --allow-host evil.example (or ONTIME_ALLOW_HOST,
                  comma-separated).'
        '422':
          description: Validation Error
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HTTPValidationError'
      security:
      - {}
      - HTTPBearer: []
  /missions/{mission_id}/cancel:
    post:
      tags:
      - missions
      summary: Cancel a queued or running mission
      description: A running robot brakes to rest where it is; the next queued mission starts.
      operationId: cancel_mission
      security:
      - {}
      - HTTPBearer: []
      parameters:
      - name: mission_id
        in: path
        required: true
        schema:
          type: string
          minLength: 1
          maxLength: 64
          examples:
          - m-3f2a9c1b7d40
          title: Mission Id
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/MissionPublic'
        '400':
          description: The body is not text in UTF-8.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'The body is not JSON text in UTF-8: send a JSON object.'
        '403':
          description: The Origin header names another site (see --allow-origin).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Origin ''https://evil.example'' is not this service''s own: writes and streams
                  are refused from other sites. Start the service with --allow-origin https://evil.example
                  to allow it.'
        '404':
          description: No mission has this id.
          content:
            application/json:
              example:
                detail: There is no mission 'm-000000000000'.
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: The mission has already ended.
          content:
            application/json:
              example:
                detail: 'Mission ''m-3f2a9c1b7d40'' has already ended (completed): there is nothing to
                  cancel.'
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: The body is over 1024 KiB.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'The request body is over 1024 KiB (1048576 bytes): split the mission or send
                  fewer waypoints.'
        '415':
          description: The body is not declared JSON.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'This write needs the header ''Content-Type: application/json'' (got ''application/x-www-form-urlencoded'');
                  send ''{}'' when there is nothing in the body.'
        '421':
          description: The Host header is not a name this service answers to (see --allow-host).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Host ''evil.example:8000'' is not a name this service answers to: it answers
                  only to this machine''s loopback names, its --host and the names given with --allow-host,
                  so that a page on another site cannot reach it through DNS rebinding. If this is the
                  service''s own name, start it with --allow-host evil.example (or ONTIME_ALLOW_HOST,
                  comma-separated).'
        '422':
          description: Validation Error
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HTTPValidationError'
      requestBody:
        required: true
        description: '`{}` (or no body, with the header ''Content-Type: application/json'')'
        content:
          application/json:
            schema:
              type: object
              maxProperties: 0
            example: {}
  /obstacles:
    get:
      tags:
      - obstacles
      summary: The obstacles in the shared world
      operationId: list_obstacles
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                items:
                  $ref: '#/components/schemas/ObstaclePublic'
                type: array
                title: Response List Obstacles
        '421':
          description: The Host header is not a name this service answers to (see --allow-host).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Host ''evil.example:8000'' is not a name this service answers to: it answers
                  only to this machine''s loopback names, its --host and the names given with --allow-host,
                  so that a page on another site cannot reach it through DNS rebinding. If this is the
                  service''s own name, start it with --allow-host evil.example (or ONTIME_ALLOW_HOST,
                  comma-separated).'
      security:
      - {}
      - HTTPBearer: []
    post:
      tags:
      - obstacles
      summary: Put an obstacle at a point, or ahead of a robot
      operationId: create_obstacle
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/ObstacleCreate'
        required: true
      responses:
        '201':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ObstaclePublic'
        '400':
          description: The body is not text in UTF-8.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'The body is not JSON text in UTF-8: send a JSON object.'
        '403':
          description: The Origin header names another site (see --allow-origin).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Origin ''https://evil.example'' is not this service''s own: writes and streams
                  are refused from other sites. Start the service with --allow-origin https://evil.example
                  to allow it.'
        '404':
          description: The robot does not exist.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: There is no robot 'amr-9'.
        '413':
          description: The body is over 1024 KiB.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'The request body is over 1024 KiB (1048576 bytes): split the mission or send
                  fewer waypoints.'
        '415':
          description: The body is not declared JSON.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'This write needs the header ''Content-Type: application/json'' (got ''application/x-www-form-urlencoded'');
                  send ''{}'' when there is nothing in the body.'
        '421':
          description: The Host header is not a name this service answers to (see --allow-host).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Host ''evil.example:8000'' is not a name this service answers to: it answers
                  only to this machine''s loopback names, its --host and the names given with --allow-host,
                  so that a page on another site cannot reach it through DNS rebinding. If this is the
                  service''s own name, start it with --allow-host evil.example (or ONTIME_ALLOW_HOST,
                  comma-separated).'
        '422':
          description: A field is invalid; each error names it in `loc` and says why in `msg`.
          content:
            application/json:
              example:
                detail:
                - type: infeasible_leg
                  loc:
                  - body
                  - waypoints
                  - 1
                  - duration_s
                  msg: leg 2 needs at least 50.97 s at the recommended limits; 45 s was planned
                  input: 45
                  ctx:
                    leg: 2
                    t_min_s: 50.97
      security:
      - {}
      - HTTPBearer: []
  /obstacles/{obstacle_id}:
    delete:
      tags:
      - obstacles
      summary: Remove an obstacle (an operator moved it away)
      description: A robot waiting for it goes on.
      operationId: delete_obstacle
      security:
      - {}
      - HTTPBearer: []
      parameters:
      - name: obstacle_id
        in: path
        required: true
        schema:
          type: string
          minLength: 1
          maxLength: 100
          examples:
          - o-1a2b3c4d
          title: Obstacle Id
      responses:
        '204':
          description: Successful Response
        '403':
          description: The Origin header names another site (see --allow-origin).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Origin ''https://evil.example'' is not this service''s own: writes and streams
                  are refused from other sites. Start the service with --allow-origin https://evil.example
                  to allow it.'
        '404':
          description: No obstacle has this id.
          content:
            application/json:
              example:
                detail: There is no obstacle 'o-1a2b3c4d'.
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: The body is over 1024 KiB.
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'The request body is over 1024 KiB (1048576 bytes): split the mission or send
                  fewer waypoints.'
        '421':
          description: The Host header is not a name this service answers to (see --allow-host).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Host ''evil.example:8000'' is not a name this service answers to: it answers
                  only to this machine''s loopback names, its --host and the names given with --allow-host,
                  so that a page on another site cannot reach it through DNS rebinding. If this is the
                  service''s own name, start it with --allow-host evil.example (or ONTIME_ALLOW_HOST,
                  comma-separated).'
        '422':
          description: Validation Error
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HTTPValidationError'
  /history/lateness:
    get:
      tags:
      - history
      summary: Lateness by robot, by cause and by map zone; on time, late, mean / p95 / max
      description: 'Over missions that ended in [since, until). Lateness statistics are over completed
        missions; a mission is on time when it ends at most 0.1 s late. Each completed mission''s lateness
        is split by cause (obstacle:<id>, queue:<mission id>, start, unknown; the shares sum to it), and
        each cause lies in a map zone, the fixture nearest to where it happened. An obstacle''s id is
        new for each disturbance, so the causes can be as many as the missions: the report lists the `causes`
        largest shares by name (largest first, then by name) and sums the rest in `other_causes`, so that
        the shares still sum to the lateness; GET /history/lateness/causes pages through all of them.
        Each robot''s lateness is split by kind of cause (obstacle, robot, queue, start, unknown), each
        zone''s too. With `Accept: text/csv`, one row per robot, listed cause and zone (`group` says which)
        and one `other_causes` row.'
      operationId: history_lateness
      parameters:
      - name: robot_id
        in: query
        required: false
        schema:
          anyOf:
          - type: string
            maxLength: 64
          - type: 'null'
          examples:
          - amr-1
          title: Robot Id
      - name: since
        in: query
        required: false
        schema:
          anyOf:
          - type: string
            pattern: ^((19[7-9][0-9]|2[0-9]{3})-((0[13578]|1[02])-(0[1-9]|[12][0-9]|3[01])|(0[469]|11)-(0[1-9]|[12][0-9]|30)|02-(0[1-9]|1[0-9]|2[0-8]))|(19(7[26]|8[048]|9[26])|2[0-9](0[48]|[2468][048]|[13579][26])|2[048]00)-02-29)[T
              ]([01][0-9]|2[0-3]):[0-5][0-9](:[0-5][0-9](\.[0-9]{1,6})?)?(Z|[+-]([01][0-9]|2[0-3]):[0-5][0-9])?$
          - type: 'null'
          description: ISO 8601; UTC if no offset; from year 1970 up to 2999 as written
          title: Since
        description: ISO 8601; UTC if no offset; from year 1970 up to 2999 as written
      - name: until
        in: query
        required: false
        schema:
          anyOf:
          - type: string
            pattern: ^((19[7-9][0-9]|2[0-9]{3})-((0[13578]|1[02])-(0[1-9]|[12][0-9]|3[01])|(0[469]|11)-(0[1-9]|[12][0-9]|30)|02-(0[1-9]|1[0-9]|2[0-8]))|(19(7[26]|8[048]|9[26])|2[0-9](0[48]|[2468][048]|[13579][26])|2[048]00)-02-29)[T
              ]([01][0-9]|2[0-3]):[0-5][0-9](:[0-5][0-9](\.[0-9]{1,6})?)?(Z|[+-]([01][0-9]|2[0-3]):[0-5][0-9])?$
          - type: 'null'
          description: ISO 8601; UTC if no offset; from year 1970 up to 2999 as written
          title: Until
        description: ISO 8601; UTC if no offset; from year 1970 up to 2999 as written
      - name: causes
        in: query
        required: false
        schema:
          type: integer
          maximum: 1000
          minimum: 0
          description: how many causes `by_cause` lists by name, the largest shares
          default: 20
          title: Causes
        description: how many causes `by_cause` lists by name, the largest shares
      responses:
        '200':
          description: 'JSON, or with `Accept: text/csv` the same as CSV with a header row.'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/LatenessReport'
            text/csv:
              schema:
                type: string
              example: 'group,key,missions,completed,on_time,late,mean_lateness_s,p95_lateness_s,max_lateness_s,lateness_share_s,delay_s

                robot,amr-1,4,4,2,2,6.9,19.1,19.8,27.6,30.3

                '
        '421':
          description: The Host header is not a name this service answers to (see --allow-host).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Host ''evil.example:8000'' is not a name this service answers to: it answers
                  only to this machine''s loopback names, its --host and the names given with --allow-host,
                  so that a page on another site cannot reach it through DNS rebinding. If this is the
                  service''s own name, start it with --allow-host evil.example (or ONTIME_ALLOW_HOST,
                  comma-separated).'
        '422':
          description: A field is invalid; each error names it in `loc` and says why in `msg`.
          content:
            application/json:
              example:
                detail:
                - type: infeasible_leg
                  loc:
                  - body
                  - waypoints
                  - 1
                  - duration_s
                  msg: leg 2 needs at least 50.97 s at the recommended limits; 45 s was planned
                  input: 45
                  ctx:
                    leg: 2
                    t_min_s: 50.97
      security:
      - {}
      - HTTPBearer: []
  /history/forecast:
    get:
      tags:
      - history
      summary: 'How well the forecasts came true: Brier skill, reliability, p90 coverage'
      description: 'Over the missions that ended in [since, until) (of `robot_id`, or all), the forecast
        each got at submit (the one of its 201) and the one made from its real start, against how it ended:
        late when it ended more than 0.1 s after its deadline. Only completed missions are judged; cancelled,
        failed and interrupted ones are counted in `not_judged` and left out. Per forecast: how many were
        judged, the share late, the mean forecast P(late), the Brier score, the Brier score of the window''s
        own share late (climatology) and the skill over it, the share of latenesses within the forecast''s
        p90, and 10 reliability bins of P(late).'
      operationId: history_forecast
      parameters:
      - name: robot_id
        in: query
        required: false
        schema:
          anyOf:
          - type: string
            maxLength: 64
          - type: 'null'
          examples:
          - amr-1
          title: Robot Id
      - name: since
        in: query
        required: false
        schema:
          anyOf:
          - type: string
            pattern: ^((19[7-9][0-9]|2[0-9]{3})-((0[13578]|1[02])-(0[1-9]|[12][0-9]|3[01])|(0[469]|11)-(0[1-9]|[12][0-9]|30)|02-(0[1-9]|1[0-9]|2[0-8]))|(19(7[26]|8[048]|9[26])|2[0-9](0[48]|[2468][048]|[13579][26])|2[048]00)-02-29)[T
              ]([01][0-9]|2[0-3]):[0-5][0-9](:[0-5][0-9](\.[0-9]{1,6})?)?(Z|[+-]([01][0-9]|2[0-3]):[0-5][0-9])?$
          - type: 'null'
          description: ended at or after; ISO 8601; UTC if no offset; from year 1970 up to 2999 as written
          title: Since
        description: ended at or after; ISO 8601; UTC if no offset; from year 1970 up to 2999 as written
      - name: until
        in: query
        required: false
        schema:
          anyOf:
          - type: string
            pattern: ^((19[7-9][0-9]|2[0-9]{3})-((0[13578]|1[02])-(0[1-9]|[12][0-9]|3[01])|(0[469]|11)-(0[1-9]|[12][0-9]|30)|02-(0[1-9]|1[0-9]|2[0-8]))|(19(7[26]|8[048]|9[26])|2[0-9](0[48]|[2468][048]|[13579][26])|2[048]00)-02-29)[T
              ]([01][0-9]|2[0-3]):[0-5][0-9](:[0-5][0-9](\.[0-9]{1,6})?)?(Z|[+-]([01][0-9]|2[0-3]):[0-5][0-9])?$
          - type: 'null'
          description: ended before; ISO 8601; UTC if no offset; from year 1970 up to 2999 as written
          title: Until
        description: ended before; ISO 8601; UTC if no offset; from year 1970 up to 2999 as written
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ForecastCalibration'
        '404':
          description: No robot has this id, nor has any mission of one in the history.
          content:
            application/json:
              example:
                detail: 'There is no robot ''amr-9'', nor any mission of one in the history: check the
                  id (GET /robots lists the robots).'
              schema:
                $ref: '#/components/schemas/Problem'
        '421':
          description: The Host header is not a name this service answers to (see --allow-host).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Host ''evil.example:8000'' is not a name this service answers to: it answers
                  only to this machine''s loopback names, its --host and the names given with --allow-host,
                  so that a page on another site cannot reach it through DNS rebinding. If this is the
                  service''s own name, start it with --allow-host evil.example (or ONTIME_ALLOW_HOST,
                  comma-separated).'
        '422':
          description: A field is invalid; each error names it in `loc` and says why in `msg`.
          content:
            application/json:
              example:
                detail:
                - type: infeasible_leg
                  loc:
                  - body
                  - waypoints
                  - 1
                  - duration_s
                  msg: leg 2 needs at least 50.97 s at the recommended limits; 45 s was planned
                  input: 45
                  ctx:
                    leg: 2
                    t_min_s: 50.97
      security:
      - {}
      - HTTPBearer: []
  /history/lateness/causes:
    get:
      tags:
      - history
      summary: Every cause of the lateness over a window, by name, largest share first, paged
      description: 'The causes of GET /history/lateness''s `by_cause` and `other_causes`, all of them:
        over the completed missions that ended in [since, until) (of `robot_id`, or all; of `kind`, or
        every kind), the largest share first, then by name. Pass `next_after` as `after` for the next
        page. A window with an `until` in the past pages through a fixed list; without one, missions that
        end while it is read can move the causes between pages. Each page sums the whole window again
        (its cost grows with the window, not with the page).'
      operationId: history_lateness_causes
      parameters:
      - name: robot_id
        in: query
        required: false
        schema:
          anyOf:
          - type: string
            maxLength: 64
          - type: 'null'
          examples:
          - amr-1
          title: Robot Id
      - name: since
        in: query
        required: false
        schema:
          anyOf:
          - type: string
            pattern: ^((19[7-9][0-9]|2[0-9]{3})-((0[13578]|1[02])-(0[1-9]|[12][0-9]|3[01])|(0[469]|11)-(0[1-9]|[12][0-9]|30)|02-(0[1-9]|1[0-9]|2[0-8]))|(19(7[26]|8[048]|9[26])|2[0-9](0[48]|[2468][048]|[13579][26])|2[048]00)-02-29)[T
              ]([01][0-9]|2[0-3]):[0-5][0-9](:[0-5][0-9](\.[0-9]{1,6})?)?(Z|[+-]([01][0-9]|2[0-3]):[0-5][0-9])?$
          - type: 'null'
          description: ended at or after; ISO 8601; UTC if no offset; from year 1970 up to 2999 as written
          title: Since
        description: ended at or after; ISO 8601; UTC if no offset; from year 1970 up to 2999 as written
      - name: until
        in: query
        required: false
        schema:
          anyOf:
          - type: string
            pattern: ^((19[7-9][0-9]|2[0-9]{3})-((0[13578]|1[02])-(0[1-9]|[12][0-9]|3[01])|(0[469]|11)-(0[1-9]|[12][0-9]|30)|02-(0[1-9]|1[0-9]|2[0-8]))|(19(7[26]|8[048]|9[26])|2[0-9](0[48]|[2468][048]|[13579][26])|2[048]00)-02-29)[T
              ]([01][0-9]|2[0-3]):[0-5][0-9](:[0-5][0-9](\.[0-9]{1,6})?)?(Z|[+-]([01][0-9]|2[0-3]):[0-5][0-9])?$
          - type: 'null'
          description: ended before; ISO 8601; UTC if no offset; from year 1970 up to 2999 as written
          title: Until
        description: ended before; ISO 8601; UTC if no offset; from year 1970 up to 2999 as written
      - name: kind
        in: query
        required: false
        schema:
          anyOf:
          - enum:
            - obstacle
            - robot
            - queue
            - start
            - unknown
            type: string
          - type: 'null'
          description: only the causes of this kind
          title: Kind
        description: only the causes of this kind
      - name: limit
        in: query
        required: false
        schema:
          type: integer
          maximum: 1000
          minimum: 1
          default: 200
          title: Limit
      - name: after
        in: query
        required: false
        schema:
          anyOf:
          - type: string
            minLength: 1
            maxLength: 400
          - type: 'null'
          description: '`next_after` of the previous page'
          title: After
        description: '`next_after` of the previous page'
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/CausePage'
        '404':
          description: No robot has this id, nor has any mission of one in the history.
          content:
            application/json:
              example:
                detail: 'There is no robot ''amr-9'', nor any mission of one in the history: check the
                  id (GET /robots lists the robots).'
              schema:
                $ref: '#/components/schemas/Problem'
        '421':
          description: The Host header is not a name this service answers to (see --allow-host).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Host ''evil.example:8000'' is not a name this service answers to: it answers
                  only to this machine''s loopback names, its --host and the names given with --allow-host,
                  so that a page on another site cannot reach it through DNS rebinding. If this is the
                  service''s own name, start it with --allow-host evil.example (or ONTIME_ALLOW_HOST,
                  comma-separated).'
        '422':
          description: A field is invalid; each error names it in `loc` and says why in `msg`.
          content:
            application/json:
              example:
                detail:
                - type: infeasible_leg
                  loc:
                  - body
                  - waypoints
                  - 1
                  - duration_s
                  msg: leg 2 needs at least 50.97 s at the recommended limits; 45 s was planned
                  input: 45
                  ctx:
                    leg: 2
                    t_min_s: 50.97
      security:
      - {}
      - HTTPBearer: []
  /history/obstacles:
    get:
      tags:
      - history
      summary: The fab's obstacle model per map zone, learned from the completed missions
      description: 'Zones are square cells of `zone_m` metres from the map''s lower-left corner, row by
        row from the bottom. Per zone: the metres of exposure there (the completed missions'' travel where
        an obstacle could have been met) and the obstacles their lasers saw there, each once (robots aside),
        the rate of obstacles per metre of exposure and the blocking-time quantiles from a hierarchical
        (empirical Bayes) model: the zone''s own history, its neighbours'' and the fab''s fitted population,
        anchored on the paper''s scenarios (blocking times from the waits and, as lower bounds, the bypasses),
        and the history''s weight; `enough` once the zone''s own history weighs `enough_weight` of its
        estimate (shown only: nothing switches on it). A zone with no history shows what its neighbours
        and the fab say. The forecast of every mission draws from this model; it moves each time a mission
        completes.'
      operationId: history_obstacles
      parameters:
      - name: with_history
        in: query
        required: false
        schema:
          type: boolean
          description: only the zones with any history (metres or obstacles)
          default: false
          title: With History
        description: only the zones with any history (metres or obstacles)
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ObstacleModelPublic'
        '421':
          description: The Host header is not a name this service answers to (see --allow-host).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Host ''evil.example:8000'' is not a name this service answers to: it answers
                  only to this machine''s loopback names, its --host and the names given with --allow-host,
                  so that a page on another site cannot reach it through DNS rebinding. If this is the
                  service''s own name, start it with --allow-host evil.example (or ONTIME_ALLOW_HOST,
                  comma-separated).'
        '422':
          description: A field is invalid; each error names it in `loc` and says why in `msg`.
          content:
            application/json:
              example:
                detail:
                - type: infeasible_leg
                  loc:
                  - body
                  - waypoints
                  - 1
                  - duration_s
                  msg: leg 2 needs at least 50.97 s at the recommended limits; 45 s was planned
                  input: 45
                  ctx:
                    leg: 2
                    t_min_s: 50.97
      security:
      - {}
      - HTTPBearer: []
  /alerts:
    get:
      tags:
      - history
      summary: The alerts sent on /ws/alerts, oldest first, filtered and paged
      operationId: list_alerts
      parameters:
      - name: since
        in: query
        required: false
        schema:
          anyOf:
          - type: string
            pattern: ^((19[7-9][0-9]|2[0-9]{3})-((0[13578]|1[02])-(0[1-9]|[12][0-9]|3[01])|(0[469]|11)-(0[1-9]|[12][0-9]|30)|02-(0[1-9]|1[0-9]|2[0-8]))|(19(7[26]|8[048]|9[26])|2[0-9](0[48]|[2468][048]|[13579][26])|2[048]00)-02-29)[T
              ]([01][0-9]|2[0-3]):[0-5][0-9](:[0-5][0-9](\.[0-9]{1,6})?)?(Z|[+-]([01][0-9]|2[0-3]):[0-5][0-9])?$
          - type: 'null'
          description: sent at or after; ISO 8601; UTC if no offset; from year 1970 up to 2999 as written
          title: Since
        description: sent at or after; ISO 8601; UTC if no offset; from year 1970 up to 2999 as written
      - name: until
        in: query
        required: false
        schema:
          anyOf:
          - type: string
            pattern: ^((19[7-9][0-9]|2[0-9]{3})-((0[13578]|1[02])-(0[1-9]|[12][0-9]|3[01])|(0[469]|11)-(0[1-9]|[12][0-9]|30)|02-(0[1-9]|1[0-9]|2[0-8]))|(19(7[26]|8[048]|9[26])|2[0-9](0[48]|[2468][048]|[13579][26])|2[048]00)-02-29)[T
              ]([01][0-9]|2[0-3]):[0-5][0-9](:[0-5][0-9](\.[0-9]{1,6})?)?(Z|[+-]([01][0-9]|2[0-3]):[0-5][0-9])?$
          - type: 'null'
          description: sent before; ISO 8601; UTC if no offset; from year 1970 up to 2999 as written
          title: Until
        description: sent before; ISO 8601; UTC if no offset; from year 1970 up to 2999 as written
      - name: type
        in: query
        required: false
        schema:
          anyOf:
          - enum:
            - margin_negative
            - margin_recovered
            - mission_late
            - mission_completed
            - worker_failed
            - mission_predicted_late
            - robot_stuck
            - vehicle_offline
            - vehicle_stale
            - vehicle_error
            - vehicle_resumed
            type: string
          - type: 'null'
          title: Type
      - name: robot_id
        in: query
        required: false
        schema:
          anyOf:
          - type: string
            maxLength: 64
          - type: 'null'
          examples:
          - amr-1
          title: Robot Id
      - name: mission_id
        in: query
        required: false
        schema:
          anyOf:
          - type: string
            maxLength: 64
          - type: 'null'
          title: Mission Id
      - name: after_id
        in: query
        required: false
        schema:
          anyOf:
          - type: integer
            maximum: 9223372036854775807
            minimum: 0
          - type: 'null'
          description: '`next_after_id` of the previous page'
          title: After Id
        description: '`next_after_id` of the previous page'
      - name: limit
        in: query
        required: false
        schema:
          type: integer
          maximum: 1000
          minimum: 1
          default: 200
          title: Limit
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/AlertPage'
        '421':
          description: The Host header is not a name this service answers to (see --allow-host).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Host ''evil.example:8000'' is not a name this service answers to: it answers
                  only to this machine''s loopback names, its --host and the names given with --allow-host,
                  so that a page on another site cannot reach it through DNS rebinding. If this is the
                  service''s own name, start it with --allow-host evil.example (or ONTIME_ALLOW_HOST,
                  comma-separated).'
        '422':
          description: A field is invalid; each error names it in `loc` and says why in `msg`.
          content:
            application/json:
              example:
                detail:
                - type: infeasible_leg
                  loc:
                  - body
                  - waypoints
                  - 1
                  - duration_s
                  msg: leg 2 needs at least 50.97 s at the recommended limits; 45 s was planned
                  input: 45
                  ctx:
                    leg: 2
                    t_min_s: 50.97
      security:
      - {}
      - HTTPBearer: []
  /healthz:
    get:
      tags:
      - health
      summary: Liveness, the world clock and the worker processes
      operationId: healthz
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Health'
  /readyz:
    get:
      tags:
      - health
      summary: 'Readiness: 200 when the store and every worker are up, 503 with the reasons'
      operationId: readyz
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Readiness'
        '503':
          description: 'Not ready: the service is stopping, the store''s writer is down, or a worker is
            starting or being restarted (`reasons` says which).'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Readiness'
  /metrics:
    get:
      tags:
      - metrics
      summary: 'Prometheus metrics: margins, lateness, missions, workers, store, streams, HTTP'
      operationId: metrics
      responses:
        '200':
          description: 'The Prometheus text exposition format (README: Metrics lists every name). Read
            with ONTIME_TOKEN or ONTIME_READ_TOKEN when a token is set.'
          content:
            text/plain:
              schema:
                type: string
              example: '# HELP ontime_robot_margin_seconds Compensable-delay margin of the robot''s running
                mission, sim seconds (negative: predicted late). Only robots that run a mission.

                # TYPE ontime_robot_margin_seconds gauge

                ontime_robot_margin_seconds{robot_id="amr-1"} 12.5

                # HELP ontime_missions_total Missions ended, by outcome (completed, cancelled, failed,
                interrupted).

                # TYPE ontime_missions_total counter

                ontime_missions_total{outcome="completed"} 3.0

                '
        '421':
          description: The Host header is not a name this service answers to (see --allow-host).
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
              example:
                detail: 'Host ''evil.example:8000'' is not a name this service answers to: it answers
                  only to this machine''s loopback names, its --host and the names given with --allow-host,
                  so that a page on another site cannot reach it through DNS rebinding. If this is the
                  service''s own name, start it with --allow-host evil.example (or ONTIME_ALLOW_HOST,
                  comma-separated).'
      security:
      - {}
      - HTTPBearer: []
components:
  schemas:
    AlertDeliveryPublic:
      properties:
        id:
          type: string
          title: Id
          description: the delivery's id, sent as X-Ontime-Delivery on every attempt (a receiver takes
            each id once)
        webhook:
          anyOf:
          - type: integer
          - type: 'null'
          title: Webhook
          description: the webhook's number, from 0, in the order configured (the --alert-webhook flags,
            then the --alert-webhook-config file's); null when it is no longer configured
        host:
          type: string
          title: Host
          description: the webhook's host, and its port when the URL names one
        state:
          type: string
          enum:
          - pending
          - delivered
          - given_up
          title: State
          description: 'pending: not delivered yet (it is being sent, waits for the robot''s earlier alerts,
            or for its retry); delivered: the receiver answered 2xx; given_up: not delivered within the
            history''s retention, or its webhook is no longer configured'
        attempts:
          type: integer
          title: Attempts
          description: attempts made so far
        last_error:
          anyOf:
          - type: string
          - type: 'null'
          title: Last Error
          description: what went wrong in the last failed attempt (no answer in time, a refused connection,
            an HTTP status other than 2xx)
        last_attempt_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Last Attempt At
          description: when the last attempt ended (its answer came, or its time ran out)
        delivered_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Delivered At
          description: when the receiver answered 2xx
        given_up_reason:
          anyOf:
          - type: string
          - type: 'null'
          title: Given Up Reason
          description: why it was given up (given_up only)
      type: object
      required:
      - id
      - webhook
      - host
      - state
      - attempts
      - last_error
      - last_attempt_at
      - delivered_at
      - given_up_reason
      title: AlertDeliveryPublic
      description: The alert's delivery to one webhook (`ontime serve --alert-webhook`).
    AlertPage:
      properties:
        alerts:
          items:
            $ref: '#/components/schemas/AlertPublic'
          type: array
          title: Alerts
        next_after_id:
          anyOf:
          - type: integer
          - type: 'null'
          title: Next After Id
          description: pass as after_id for the next page
      type: object
      required:
      - alerts
      - next_after_id
      title: AlertPage
      examples:
      - alerts:
        - deliveries:
          - attempts: 1
            delivered_at: '2025-01-02T03:06:12.431Z'
            host: mes.fab.example
            id: 6f1c2e0a-93b4-4d7e-8a51-0c2b9d4e7f13
            last_attempt_at: '2025-01-02T03:06:12.431Z'
            state: delivered
            webhook: 0
          id: 41
          margin_s: -3.2
          message: 'Mission m-7c1e0b2a9f33 on robot amr-1 is predicted 3.2 s late before it starts (margin
            -3.2 s): it starts after mission m-3f2a9c1b7d40 on the same robot, which is predicted 8.2
            s late because of obstacle m-3f2a9c1b7d40-d1.'
          mission_id: m-7c1e0b2a9f33
          predicted_lateness_s: 3.2
          robot_id: amr-1
          time: '2025-01-02T03:06:12.400Z'
          type: mission_predicted_late
        - deliveries:
          - attempts: 3
            host: mes.fab.example
            id: 0b7d3a52-1e64-4c8f-9f2a-5d8e6c1b4a90
            last_attempt_at: '2025-01-02T03:06:31.120Z'
            last_error: No answer within 10 s.
            state: pending
            webhook: 0
          id: 42
          margin_s: -12.4
          message: Robot amr-2 has stood still for 60.1 s on mission m-5d0e8a71c2b9, waiting for robot
            amr-4 (mode yielding).
          mission_id: m-5d0e8a71c2b9
          mode: yielding
          predicted_lateness_s: 12.4
          robot_id: amr-2
          still_s: 60.1
          t_s: 131.5
          time: '2025-01-02T03:06:14.900Z'
          type: robot_stuck
          waiting_for: amr-4
          x: 50.001
          y: 52.27
    AlertPublic:
      properties:
        id:
          type: integer
          title: Id
          description: 'grows with every alert: pass the last as after_id'
        type:
          type: string
          enum:
          - margin_negative
          - margin_recovered
          - mission_late
          - mission_completed
          - worker_failed
          - mission_predicted_late
          - robot_stuck
          - vehicle_offline
          - vehicle_stale
          - vehicle_error
          - vehicle_resumed
          title: Type
        robot_id:
          type: string
          title: Robot Id
        mission_id:
          anyOf:
          - type: string
          - type: 'null'
          title: Mission Id
        t_s:
          anyOf:
          - type: number
          - type: 'null'
          title: T S
        time:
          type: string
          title: Time
        margin_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Margin S
        predicted_lateness_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Predicted Lateness S
        message:
          type: string
          title: Message
        waiting_for:
          anyOf:
          - type: string
          - type: 'null'
          title: Waiting For
          description: 'robot_stuck: the robot it yields to or whose footprint stopped it; null when nothing
            is known (and in the other alerts)'
        mode:
          anyOf:
          - type: string
            enum:
            - idle
            - following
            - recovering
            - stopping
            - waiting
            - bypassing
            - yielding
            - done
          - type: 'null'
          title: Mode
          description: 'robot_stuck: the robot''s mode while it stands'
        still_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Still S
          description: '[s] robot_stuck: world time the robot has stood still'
        x:
          anyOf:
          - type: number
          - type: 'null'
          title: X
          description: '[m] robot_stuck: its true position, world frame'
        y:
          anyOf:
          - type: number
          - type: 'null'
          title: Y
          description: '[m] robot_stuck'
        deliveries:
          items:
            $ref: '#/components/schemas/AlertDeliveryPublic'
          type: array
          title: Deliveries
          description: its delivery to each alert webhook configured when it was raised (none without
            webhooks)
      type: object
      required:
      - id
      - type
      - robot_id
      - mission_id
      - t_s
      - time
      - margin_s
      - predicted_lateness_s
      - message
      title: AlertPublic
    CalibrationPublic:
      properties:
        n:
          type: integer
          title: N
          description: 'completed missions of the window with this forecast: judged'
        without_forecast:
          type: integer
          title: Without Forecast
          description: completed missions of the window without it (stored before the service kept forecasts,
            or the service stopped before it was made)
        late_share:
          anyOf:
          - type: number
          - type: 'null'
          title: Late Share
          description: the share of the judged missions that ended more than 0.1 s late
        mean_p_late:
          anyOf:
          - type: number
          - type: 'null'
          title: Mean P Late
          description: their mean forecast P(late)
        brier:
          anyOf:
          - type: number
          - type: 'null'
          title: Brier
          description: 'mean of (P(late) - late)^2 over them, late 1 or 0: 0 is perfect'
        brier_climatology:
          anyOf:
          - type: number
          - type: 'null'
          title: Brier Climatology
          description: 'the Brier score of forecasting every mission at the window''s own share late:
            late_share * (1 - late_share)'
        brier_skill:
          anyOf:
          - type: number
          - type: 'null'
          title: Brier Skill
          description: '1 - brier / brier_climatology: 1 perfect, 0 no better than the share late, negative
            worse; null when brier_climatology is 0 (every judged mission on time, or every one late:
            no forecast can beat the base rate, and brier says how near it came) or when nothing was judged'
        p90_coverage:
          anyOf:
          - type: number
          - type: 'null'
          title: P90 Coverage
          description: the share of the judged missions whose lateness was at or below the forecast's
            lateness_p90_s (a mission on time, 0.1 s late or less, is within any p90); 0.9 when the tail
            is right
        bins:
          items:
            $ref: '#/components/schemas/ReliabilityBin'
          type: array
          title: Bins
          description: 10 bins of forecast P(late), [0, 0.1) to [0.9, 1], each with its count
      type: object
      required:
      - n
      - without_forecast
      - late_share
      - mean_p_late
      - brier
      - brier_climatology
      - brier_skill
      - p90_coverage
      - bins
      title: CalibrationPublic
      description: The forecasts made at one moment of the missions' lives, judged on their outcomes.
    CauseLateness:
      properties:
        cause:
          type: string
          title: Cause
          description: obstacle:<id>, robot:<id>, queue:<mission id>, start or unknown
        missions:
          type: integer
          title: Missions
          description: completed missions it delayed or made late
        lateness_share_s:
          type: number
          title: Lateness Share S
          description: '[s] its share of their lateness, in all'
        delay_s:
          type: number
          title: Delay S
          description: '[s] the delay it caused, absorbed or not'
      type: object
      required:
      - cause
      - missions
      - lateness_share_s
      - delay_s
      title: CauseLateness
    CausePage:
      properties:
        causes:
          items:
            $ref: '#/components/schemas/CauseLateness'
          type: array
          title: Causes
          description: largest share first, then by name
        total:
          type: integer
          title: Total
          description: distinct causes in the window (of the kind asked for)
        next_after:
          anyOf:
          - type: string
          - type: 'null'
          title: Next After
          description: pass as `after` for the next page; null on the last page
      type: object
      required:
      - causes
      - total
      - next_after
      title: CausePage
      examples:
      - causes:
        - cause: obstacle:m-3f2a9c1b7d40-d1
          delay_s: 46.3
          lateness_share_s: 19.8
          missions: 1
        total: 1
    CausePublic:
      properties:
        cause:
          type: string
          title: Cause
          description: obstacle:<id>, queue:<mission id> (the wait behind that mission), start (the robot's
            own start delay, or a due_at out of reach at submit) or unknown
        lateness_share_s:
          type: number
          title: Lateness Share S
          description: '[s] its share of the final lateness; the shares sum to lateness_s'
        delay_s:
          type: number
          title: Delay S
          description: '[s] the delay it caused in all, absorbed or not'
        zone:
          anyOf:
          - type: string
          - type: 'null'
          title: Zone
          description: 'the map zone where it happened: the name of the nearest fixture'
      type: object
      required:
      - cause
      - lateness_share_s
      - delay_s
      - zone
      title: CausePublic
    DispatchCandidate:
      properties:
        robot_id:
          type: string
          title: Robot Id
        feasible:
          type: boolean
          title: Feasible
        predicted_lateness_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Predicted Lateness S
          description: '[s] the schedule''s deterministic prediction on this robot; null if infeasible'
        p_late:
          anyOf:
          - type: number
          - type: 'null'
          title: P Late
          description: the forecast's P(late) on this robot
        predicted_start_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Predicted Start At
          description: 'ISO 8601: when it would start there (where the robot''s queue ends)'
        note:
          type: string
          title: Note
          description: why it cannot take the mission, or how it compares
      type: object
      required:
      - robot_id
      - feasible
      - predicted_lateness_s
      - p_late
      - predicted_start_at
      - note
      title: DispatchCandidate
    DispatchPublic:
      properties:
        robot_id:
          type: string
          title: Robot Id
          description: the robot chosen
        reason:
          type: string
          title: Reason
          description: why this one, in words
        candidates:
          items:
            $ref: '#/components/schemas/DispatchCandidate'
          type: array
          title: Candidates
          description: 'every robot considered, by id: feasible ones by predicted lateness, then P(late),
            then predicted start, then id'
      type: object
      required:
      - robot_id
      - reason
      - candidates
      title: DispatchPublic
      description: Which robot took a mission posted without `robot_id`, and why.
      examples:
      - candidates:
        - feasible: true
          note: P(late) 0.41
          p_late: 0.41
          predicted_lateness_s: 0.0
          predicted_start_at: '2025-01-02T03:04:05.000Z'
          robot_id: amr-1
        - feasible: true
          note: chosen
          p_late: 0.03
          predicted_lateness_s: 0.0
          predicted_start_at: '2025-01-02T03:04:05.000Z'
          robot_id: amr-2
        reason: lowest predicted lateness (0.00 s), then lowest P(late) (0.03 against 0.41 for amr-1)
        robot_id: amr-2
    DisturbanceIn:
      properties:
        at_s:
          type: number
          maximum: 1000000.0
          minimum: 0.0
          title: At S
          description: '[s] since the mission started (with at_m: the earliest time, 0 for any)'
        at_m:
          anyOf:
          - type: number
            minimum: 0.0
          - type: 'null'
          title: At M
          description: '[m] with ahead_m: it steps in once the robot has also come this far along its
            route (its legs'' lengths summed from the mission''s start, at most the route''s length):
            an obstacle of a place rather than of a moment'
        width_m:
          type: number
          maximum: 20.0
          exclusiveMinimum: 0.0
          title: Width M
          description: '[m] across the path'
        depth_m:
          type: number
          maximum: 20.0
          exclusiveMinimum: 0.0
          title: Depth M
          description: '[m] along the path'
        lifetime_s:
          anyOf:
          - type: number
            maximum: 1000000.0
            exclusiveMinimum: 0.0
          - type: 'null'
          title: Lifetime S
          description: '[s] from its appearance; null: until removed'
        ahead_m:
          anyOf:
          - type: number
            maximum: 100.0
            exclusiveMinimum: 0.0
          - type: 'null'
          title: Ahead M
          description: '[m] ahead of the robot'
        offset_m:
          type: number
          maximum: 100.0
          minimum: -100.0
          title: Offset M
          description: '[m] to the left of the path'
          default: 0.0
        x:
          anyOf:
          - type: number
            maximum: 160.0
            minimum: -10.0
          - type: 'null'
          title: X
          description: 'on the map ''paper'': from -10 to 160'
        y:
          anyOf:
          - type: number
            maximum: 62.0
            minimum: -12.0
          - type: 'null'
          title: Y
          description: 'on the map ''paper'': from -12 to 62'
        yaw_rad:
          type: number
          maximum: 1000.0
          minimum: -1000.0
          title: Yaw Rad
          default: 0.0
      additionalProperties: false
      type: object
      required:
      - at_s
      - width_m
      - depth_m
      title: DisturbanceIn
      description: 'A scripted obstacle that steps in during the mission (at `at_s`, or once the robot

        has come `at_m` along its route), at (`x`, `y`) or `ahead_m` ahead: a scenario replayed

        on this mission''s robot. Only this robot meets it (it is shown, and an operator may

        remove it); POST /obstacles puts one that every robot sees.'
    EventPublic:
      properties:
        t_s:
          anyOf:
          - type: number
          - type: 'null'
          title: T S
          description: '[s] since mission start'
        time:
          type: string
          title: Time
        kind:
          type: string
          title: Kind
        data:
          additionalProperties: true
          type: object
          title: Data
      type: object
      required:
      - t_s
      - time
      - kind
      - data
      title: EventPublic
    ForecastCalibration:
      properties:
        since:
          anyOf:
          - type: string
          - type: 'null'
          title: Since
        until:
          anyOf:
          - type: string
          - type: 'null'
          title: Until
        ended:
          type: integer
          title: Ended
          description: missions that ended in [since, until)
        completed:
          type: integer
          title: Completed
          description: 'of them, completed: the ones whose outcome is judged'
        not_judged:
          additionalProperties:
            type: integer
          type: object
          title: Not Judged
          description: 'the others, by status (cancelled, failed, interrupted): a mission that did not
            complete has no lateness to judge its forecast by, and is left out'
        at_submit:
          $ref: '#/components/schemas/CalibrationPublic'
          description: the forecast of the 201 (from the predicted start, behind the queue)
        at_start:
          $ref: '#/components/schemas/CalibrationPublic'
          description: the forecast made from the mission's real start, when its robot began it, with
            the obstacle model of that moment
      type: object
      required:
      - since
      - until
      - ended
      - completed
      - not_judged
      - at_submit
      - at_start
      title: ForecastCalibration
      examples:
      - at_start:
          bins:
          - late_share: 0.025
            mean_p_late: 0.0207
            n: 80
            p_high: 0.1
            p_low: 0.0
          - late_share: 0.1333
            mean_p_late: 0.1487
            n: 15
            p_high: 0.2
            p_low: 0.1
          - late_share: 0.2857
            mean_p_late: 0.2514
            n: 14
            p_high: 0.3
            p_low: 0.2
          - late_share: 0.3846
            mean_p_late: 0.3492
            n: 13
            p_high: 0.4
            p_low: 0.3
          - late_share: 0.5
            mean_p_late: 0.4475
            n: 12
            p_high: 0.5
            p_low: 0.4
          - late_share: 0.5
            mean_p_late: 0.5518
            n: 12
            p_high: 0.6
            p_low: 0.5
          - late_share: 0.6154
            mean_p_late: 0.6462
            n: 13
            p_high: 0.7
            p_low: 0.6
          - late_share: 0.8333
            mean_p_late: 0.7508
            n: 12
            p_high: 0.8
            p_low: 0.7
          - late_share: 0.8462
            mean_p_late: 0.8462
            n: 13
            p_high: 0.9
            p_low: 0.8
          - late_share: 1.0
            mean_p_late: 0.9643
            n: 14
            p_high: 1.0
            p_low: 0.9
          brier: 0.1498
          brier_climatology: 0.2205
          brier_skill: 0.3206
          late_share: 0.3283
          mean_p_late: 0.3191
          n: 198
          p90_coverage: 0.8939
          without_forecast: 2
        at_submit:
          bins:
          - late_share: 0.0563
            mean_p_late: 0.0312
            n: 71
            p_high: 0.1
            p_low: 0.0
          - late_share: 0.1818
            mean_p_late: 0.1493
            n: 22
            p_high: 0.2
            p_low: 0.1
          - late_share: 0.2632
            mean_p_late: 0.2511
            n: 19
            p_high: 0.3
            p_low: 0.2
          - late_share: 0.4118
            mean_p_late: 0.3488
            n: 17
            p_high: 0.4
            p_low: 0.3
          - late_share: 0.375
            mean_p_late: 0.4431
            n: 16
            p_high: 0.5
            p_low: 0.4
          - late_share: 0.5714
            mean_p_late: 0.5502
            n: 14
            p_high: 0.6
            p_low: 0.5
          - late_share: 0.6923
            mean_p_late: 0.6478
            n: 13
            p_high: 0.7
            p_low: 0.6
          - late_share: 0.7273
            mean_p_late: 0.7467
            n: 11
            p_high: 0.8
            p_low: 0.7
          - late_share: 0.8889
            mean_p_late: 0.8519
            n: 9
            p_high: 0.9
            p_low: 0.8
          - late_share: 1.0
            mean_p_late: 0.9625
            n: 8
            p_high: 1.0
            p_low: 0.9
          brier: 0.1702
          brier_climatology: 0.2211
          brier_skill: 0.2302
          late_share: 0.33
          mean_p_late: 0.3125
          n: 200
          p90_coverage: 0.885
          without_forecast: 0
        completed: 200
        ended: 212
        not_judged:
          cancelled: 9
          failed: 1
          interrupted: 2
        since: '2025-01-01T00:00:00.000Z'
    ForecastPublic:
      properties:
        p_late:
          type: number
          title: P Late
          description: share of the draws that end more than 0.1 s after the deadline
        lateness_p50_s:
          type: number
          title: Lateness P50 S
          description: '[s] median lateness over the draws (0: on time)'
        lateness_p90_s:
          type: number
          title: Lateness P90 S
          description: '[s] 90th percentile of the lateness'
        samples:
          type: integer
          title: Samples
          description: how many draws
      type: object
      required:
      - p_late
      - lateness_p50_s
      - lateness_p90_s
      - samples
      title: ForecastPublic
      description: 'How likely the mission is to be late: Monte Carlo over the obstacles the fab''s model

        (GET /history/obstacles) draws along what remains of its route, each met with the

        navigator''s own decision for that place (bypass or wait) and recovered at the max

        limits; behind the draws of the missions ahead of it on its robot.'
      examples:
      - lateness_p50_s: 0.0
        lateness_p90_s: 4.8
        p_late: 0.12
        samples: 1000
    HTTPValidationError:
      properties:
        detail:
          items:
            $ref: '#/components/schemas/ValidationError'
          type: array
          title: Detail
      type: object
      title: HTTPValidationError
    Health:
      properties:
        status:
          type: string
          enum:
          - ok
          - degraded
          title: Status
        world_t_s:
          type: number
          title: World T S
          description: '[s] world sim time since the service started'
        speed:
          type: number
          title: Speed
        map:
          type: string
          title: Map
        robots:
          type: integer
          title: Robots
        dashboard_port:
          anyOf:
          - type: integer
          - type: 'null'
          title: Dashboard Port
        workers:
          items:
            $ref: '#/components/schemas/WorkerHealth'
          type: array
          title: Workers
      type: object
      required:
      - status
      - world_t_s
      - speed
      - map
      - robots
      - dashboard_port
      - workers
      title: Health
      examples:
      - dashboard_port: 8080
        map: paper
        robots: 3
        speed: 1.0
        status: ok
        workers:
        - alive: true
          index: 0
          late_steps: 3
          pid: 4242
          restarts: 0
          robots:
          - amr-1
          send_blocked_s: 0.8
          steps: 123400
        world_t_s: 1234.5
    LatenessReport:
      properties:
        since:
          anyOf:
          - type: string
          - type: 'null'
          title: Since
        until:
          anyOf:
          - type: string
          - type: 'null'
          title: Until
        robots:
          items:
            $ref: '#/components/schemas/RobotLateness'
          type: array
          title: Robots
        by_cause:
          items:
            $ref: '#/components/schemas/CauseLateness'
          type: array
          title: By Cause
          description: the `causes` largest shares, largest first (then by name); the rest in `other_causes`,
            all of them paged by GET /history/lateness/causes
        other_causes:
          $ref: '#/components/schemas/OtherCauses'
        by_zone:
          items:
            $ref: '#/components/schemas/ZoneLateness'
          type: array
          title: By Zone
          description: 'every zone (a map''s fixtures: a few dozen), largest share first'
      type: object
      required:
      - since
      - until
      - robots
      - by_cause
      - other_causes
      - by_zone
      title: LatenessReport
      examples:
      - by_cause:
        - cause: obstacle:m-3f2a9c1b7d40-d1
          delay_s: 46.3
          lateness_share_s: 19.8
          missions: 1
        by_zone:
        - causes:
            obstacle: 19.8
          delay_s: 46.3
          lateness_share_s: 19.8
          missions: 1
          zone: CVD cluster C2
        other_causes:
          causes: 1
          delay_s: 7.8
          lateness_share_s: 7.8
          missions: 1
        robots:
        - completed: 4
          delay_by_cause_s:
            bypass: 9.3
            wait: 21.0
          late: 2
          lateness_by_kind_s:
            obstacle: 19.8
            queue: 7.8
          max_lateness_s: 19.8
          mean_lateness_s: 6.9
          missions: 4
          on_time: 2
          p95_lateness_s: 19.1
          robot_id: amr-1
    LegPublic:
      properties:
        index:
          type: integer
          title: Index
          description: 'from 1: leg i ends at waypoints[i - 1]'
        start:
          $ref: '#/components/schemas/Pose'
        end:
          $ref: '#/components/schemas/Pose'
        duration_s:
          type: number
          title: Duration S
          description: '[s] planned'
        distance_m:
          type: number
          title: Distance M
        t_min_s:
          type: number
          title: T Min S
          description: '[s] minimum time at the recommended limits'
        t_min_max_s:
          type: number
          title: T Min Max S
          description: '[s] minimum time at the max limits'
        planned_start_s:
          type: number
          title: Planned Start S
          description: '[s] since mission start'
        planned_end_s:
          type: number
          title: Planned End S
        planned_start_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Planned Start At
          description: ISO 8601 (estimated while queued)
        planned_end_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Planned End At
        actual_end_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Actual End S
        actual_end_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Actual End At
        lateness_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Lateness S
          description: '[s] actual minus planned end, >= 0'
      type: object
      required:
      - index
      - start
      - end
      - duration_s
      - distance_m
      - t_min_s
      - t_min_max_s
      - planned_start_s
      - planned_end_s
      - planned_start_at
      - planned_end_at
      title: LegPublic
    MissionCreate:
      properties:
        robot_id:
          anyOf:
          - type: string
            maxLength: 64
            minLength: 1
            pattern: ^[A-Za-z0-9][A-Za-z0-9_.-]*$
            description: Letters, digits, `_`, `.` and `-`, starting with a letter or digit.
            examples:
            - amr-1
          - type: 'null'
          title: Robot Id
          description: 'the robot to queue it on; leave it out and ontime chooses the robot (idle or with
            a queue) with the lowest predicted lateness, then the lowest P(late) (without due_at, against
            one deadline for all: the earliest predicted start any robot gives, plus the legs'' durations):
            the answer''s `dispatch` says which robots it considered and why'
        start:
          anyOf:
          - $ref: '#/components/schemas/PoseIn'
          - type: 'null'
          description: 'optional, as in an `ontime simulate` file: it must be the robot''s pose (or where
            its queue ends), within 0.1 m'
        waypoints:
          items:
            $ref: '#/components/schemas/WaypointIn'
          type: array
          maxItems: 1000
          minItems: 1
          title: Waypoints
        policy:
          type: string
          enum:
          - asap
          - deadline
          title: Policy
          description: 'asap: catch up as early as possible, then follow the plan again; deadline: end
            the current leg exactly on time with the lowest peak speed'
          default: asap
        start_at:
          anyOf:
          - type: string
            pattern: ^((19[7-9][0-9]|2[0-9]{3})-((0[13578]|1[02])-(0[1-9]|[12][0-9]|3[01])|(0[469]|11)-(0[1-9]|[12][0-9]|30)|02-(0[1-9]|1[0-9]|2[0-8]))|(19(7[26]|8[048]|9[26])|2[0-9](0[48]|[2468][048]|[13579][26])|2[048]00)-02-29)[T
              ]([01][0-9]|2[0-3]):[0-5][0-9](:[0-5][0-9](\.[0-9]{1,6})?)?(Z|[+-]([01][0-9]|2[0-3]):[0-5][0-9])?$
          - type: 'null'
          title: Start At
          description: ISO 8601 wall time before which the mission does not start (UTC if no zone); at
            most 366 days ahead
        disturbances:
          items:
            $ref: '#/components/schemas/DisturbanceIn'
          type: array
          maxItems: 100
          title: Disturbances
        due_at:
          anyOf:
          - type: string
            pattern: ^((19[7-9][0-9]|2[0-9]{3})-((0[13578]|1[02])-(0[1-9]|[12][0-9]|3[01])|(0[469]|11)-(0[1-9]|[12][0-9]|30)|02-(0[1-9]|1[0-9]|2[0-8]))|(19(7[26]|8[048]|9[26])|2[0-9](0[48]|[2468][048]|[13579][26])|2[048]00)-02-29)[T
              ]([01][0-9]|2[0-3]):[0-5][0-9](:[0-5][0-9](\.[0-9]{1,6})?)?(Z|[+-]([01][0-9]|2[0-3]):[0-5][0-9])$
          - type: 'null'
          title: Due At
          description: 'ISO 8601 wall time with a UTC offset (e.g. 2025-01-02T10:42:00+01:00) by which
            the mission must end, as the MES gives it: its deadline. Without it, the deadline is fixed
            at submit: the predicted start then plus the legs'' durations'
        if_late:
          type: string
          enum:
          - accept
          - reject
          title: If Late
          description: 'a due_at that cannot be met even at the max limits from the predicted start: accept
            the mission (it is flagged at once: a mission_predicted_late alert) or reject it (422 naming
            the predicted lateness)'
          default: accept
      additionalProperties: false
      type: object
      required:
      - waypoints
      title: MissionCreate
      description: A transport mission; it starts from the robot's pose (or where its queue ends).
      examples:
      - disturbances:
        - ahead_m: 3
          at_s: 20
          depth_m: 0.5
          lifetime_s: 8
          width_m: 1
        policy: asap
        robot_id: amr-1
        waypoints:
        - duration_s: 60
          theta: 0
          x: 50
          y: 50
        - duration_s: 60
          theta: 0
          x: 90
          y: 0
        - duration_s: 60
          theta: 0
          x: 150
          y: 1
    MissionCreated:
      properties:
        id:
          type: string
          title: Id
        robot_id:
          type: string
          title: Robot Id
        status:
          type: string
          enum:
          - queued
          - running
          - completed
          - cancelled
          - failed
          - interrupted
          title: Status
        policy:
          type: string
          title: Policy
        start:
          $ref: '#/components/schemas/Pose'
        waypoints:
          items:
            additionalProperties:
              type: number
            type: object
          type: array
          title: Waypoints
        disturbances:
          items:
            additionalProperties: true
            type: object
          type: array
          title: Disturbances
        legs:
          items:
            $ref: '#/components/schemas/LegPublic'
          type: array
          title: Legs
        due_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Due At
          description: 'ISO 8601 UTC: the due time given, if any'
        deadline_s:
          type: number
          title: Deadline S
          description: '[s] the deadline, since the start (the predicted start while queued)'
        deadline_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Deadline At
          description: 'ISO 8601: the deadline, absolute: due_at, or the predicted start at submit plus
            the legs'' durations; fixed at submit, it never moves'
        predicted_start_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Predicted Start At
          description: 'ISO 8601: predicted while queued; the start once started (null if never)'
        predicted_end_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Predicted End At
          description: 'ISO 8601: predicted while queued or running; the end once ended'
        margin_start_s:
          type: number
          title: Margin Start S
          description: '[s] the margin at the start (predicted while queued)'
        margin_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Margin S
          description: '[s] deadline − (earliest end at the max limits): predicted from the predicted
            start while queued, live while running, final once ended'
        predicted_lateness_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Predicted Lateness S
          description: '[s] max(0, −margin_s) while queued or running; the final lateness once completed'
        lateness_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Lateness S
          description: '[s] against the deadline: final once ended (0 when on time); predicted while running;
            null while queued (see predicted_lateness_s)'
        causes:
          items:
            $ref: '#/components/schemas/CausePublic'
          type: array
          title: Causes
          description: a completed mission's lateness split by cause (the shares sum to lateness_s); empty
            before
        leg:
          anyOf:
          - type: integer
          - type: 'null'
          title: Leg
          description: the current leg, from 1
        t_s:
          anyOf:
          - type: number
          - type: 'null'
          title: T S
          description: '[s] sim time since start, latest known'
        created_at:
          type: string
          title: Created At
        start_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Start At
        started_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Started At
        ended_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Ended At
        reason:
          anyOf:
          - type: string
          - type: 'null'
          title: Reason
          description: why it failed, was cancelled or interrupted
        forecast:
          anyOf:
          - $ref: '#/components/schemas/ForecastPublic'
          - type: 'null'
          description: 'P(late) and the lateness quantiles of what remains of the mission (queued: behind
            the draws of the missions ahead of it on its robot; running: from where it is), over the fab''s
            obstacle model; null once it has ended'
        dispatch:
          anyOf:
          - $ref: '#/components/schemas/DispatchPublic'
          - type: 'null'
          description: the robots considered and why this one, when the body left robot_id out
      type: object
      required:
      - id
      - robot_id
      - status
      - policy
      - start
      - waypoints
      - disturbances
      - legs
      - due_at
      - deadline_s
      - deadline_at
      - predicted_start_at
      - predicted_end_at
      - margin_start_s
      - margin_s
      - predicted_lateness_s
      - lateness_s
      - causes
      - created_at
      - start_at
      - started_at
      - ended_at
      - reason
      - dispatch
      title: MissionCreated
      description: 'The 201 answer: the mission as queued, its forecast at submit, and how its robot was

        chosen (null when the body named it).'
      examples:
      - causes: []
        created_at: '2025-01-02T03:04:05.000Z'
        deadline_at: '2025-01-02T03:07:05.000Z'
        deadline_s: 180
        disturbances:
        - ahead_m: 3
          at_s: 20
          depth_m: 0.5
          lifetime_s: 8
          width_m: 1
        forecast:
          lateness_p50_s: 0.0
          lateness_p90_s: 4.8
          p_late: 0.12
          samples: 1000
        id: m-3f2a9c1b7d40
        lateness_s: 0.0
        leg: 1
        legs:
        - distance_m: 70.71
          duration_s: 60
          end:
            theta: 0
            x: 50
            y: 50
          index: 1
          planned_end_at: '2025-01-02T03:05:05.000Z'
          planned_end_s: 60
          planned_start_at: '2025-01-02T03:04:05.000Z'
          planned_start_s: 0
          start:
            theta: 0
            x: 0
            y: 0
          t_min_max_s: 40.1
          t_min_s: 55.88
        margin_s: 48.2
        margin_start_s: 48.2
        policy: asap
        predicted_end_at: '2025-01-02T03:07:05.000Z'
        predicted_lateness_s: 0.0
        predicted_start_at: '2025-01-02T03:04:05.000Z'
        robot_id: amr-1
        start:
          theta: 0
          x: 0
          y: 0
        started_at: '2025-01-02T03:04:05.000Z'
        status: queued
        t_s: 0.0
        waypoints:
        - duration_s: 60
          theta: 0
          x: 50
          y: 50
        - duration_s: 60
          theta: 0
          x: 90
          y: 0
        - duration_s: 60
          theta: 0
          x: 150
          y: 1
    MissionDetail:
      properties:
        id:
          type: string
          title: Id
        robot_id:
          type: string
          title: Robot Id
        status:
          type: string
          enum:
          - queued
          - running
          - completed
          - cancelled
          - failed
          - interrupted
          title: Status
        policy:
          type: string
          title: Policy
        start:
          $ref: '#/components/schemas/Pose'
        waypoints:
          items:
            additionalProperties:
              type: number
            type: object
          type: array
          title: Waypoints
        disturbances:
          items:
            additionalProperties: true
            type: object
          type: array
          title: Disturbances
        legs:
          items:
            $ref: '#/components/schemas/LegPublic'
          type: array
          title: Legs
        due_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Due At
          description: 'ISO 8601 UTC: the due time given, if any'
        deadline_s:
          type: number
          title: Deadline S
          description: '[s] the deadline, since the start (the predicted start while queued)'
        deadline_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Deadline At
          description: 'ISO 8601: the deadline, absolute: due_at, or the predicted start at submit plus
            the legs'' durations; fixed at submit, it never moves'
        predicted_start_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Predicted Start At
          description: 'ISO 8601: predicted while queued; the start once started (null if never)'
        predicted_end_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Predicted End At
          description: 'ISO 8601: predicted while queued or running; the end once ended'
        margin_start_s:
          type: number
          title: Margin Start S
          description: '[s] the margin at the start (predicted while queued)'
        margin_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Margin S
          description: '[s] deadline − (earliest end at the max limits): predicted from the predicted
            start while queued, live while running, final once ended'
        predicted_lateness_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Predicted Lateness S
          description: '[s] max(0, −margin_s) while queued or running; the final lateness once completed'
        lateness_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Lateness S
          description: '[s] against the deadline: final once ended (0 when on time); predicted while running;
            null while queued (see predicted_lateness_s)'
        causes:
          items:
            $ref: '#/components/schemas/CausePublic'
          type: array
          title: Causes
          description: a completed mission's lateness split by cause (the shares sum to lateness_s); empty
            before
        leg:
          anyOf:
          - type: integer
          - type: 'null'
          title: Leg
          description: the current leg, from 1
        t_s:
          anyOf:
          - type: number
          - type: 'null'
          title: T S
          description: '[s] sim time since start, latest known'
        created_at:
          type: string
          title: Created At
        start_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Start At
        started_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Started At
        ended_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Ended At
        reason:
          anyOf:
          - type: string
          - type: 'null'
          title: Reason
          description: why it failed, was cancelled or interrupted
        events:
          items:
            $ref: '#/components/schemas/EventPublic'
          type: array
          title: Events
        forecast:
          anyOf:
          - $ref: '#/components/schemas/ForecastPublic'
          - type: 'null'
          description: 'P(late) and the lateness quantiles of what remains of the mission (queued: behind
            the draws of the missions ahead of it on its robot; running: from where it is), over the fab''s
            obstacle model; null once it has ended'
      type: object
      required:
      - id
      - robot_id
      - status
      - policy
      - start
      - waypoints
      - disturbances
      - legs
      - due_at
      - deadline_s
      - deadline_at
      - predicted_start_at
      - predicted_end_at
      - margin_start_s
      - margin_s
      - predicted_lateness_s
      - lateness_s
      - causes
      - created_at
      - start_at
      - started_at
      - ended_at
      - reason
      - events
      title: MissionDetail
      examples:
      - causes: []
        created_at: '2025-01-02T03:04:05.000Z'
        deadline_at: '2025-01-02T03:07:05.000Z'
        deadline_s: 180
        disturbances:
        - ahead_m: 3
          at_s: 20
          depth_m: 0.5
          lifetime_s: 8
          width_m: 1
        events:
        - data:
            action: bypass_left
            leg: 1
          kind: obstacle_action
          t_s: 21.3
          time: '2025-01-02T03:04:26.300Z'
        forecast:
          lateness_p50_s: 0.0
          lateness_p90_s: 4.8
          p_late: 0.12
          samples: 1000
        id: m-3f2a9c1b7d40
        lateness_s: 0.0
        leg: 1
        legs:
        - distance_m: 70.71
          duration_s: 60
          end:
            theta: 0
            x: 50
            y: 50
          index: 1
          planned_end_at: '2025-01-02T03:05:05.000Z'
          planned_end_s: 60
          planned_start_at: '2025-01-02T03:04:05.000Z'
          planned_start_s: 0
          start:
            theta: 0
            x: 0
            y: 0
          t_min_max_s: 40.1
          t_min_s: 55.88
        margin_s: 48.2
        margin_start_s: 48.2
        policy: asap
        predicted_end_at: '2025-01-02T03:07:05.000Z'
        predicted_lateness_s: 0.0
        predicted_start_at: '2025-01-02T03:04:05.000Z'
        robot_id: amr-1
        start:
          theta: 0
          x: 0
          y: 0
        started_at: '2025-01-02T03:04:05.000Z'
        status: running
        t_s: 0.0
        waypoints:
        - duration_s: 60
          theta: 0
          x: 50
          y: 50
        - duration_s: 60
          theta: 0
          x: 90
          y: 0
        - duration_s: 60
          theta: 0
          x: 150
          y: 1
    MissionPage:
      properties:
        missions:
          items:
            $ref: '#/components/schemas/MissionPublic'
          type: array
          title: Missions
        next_cursor:
          anyOf:
          - type: string
          - type: 'null'
          title: Next Cursor
          description: pass as `cursor` for the next page
        skipped:
          type: integer
          title: Skipped
          description: stored missions of this page that could not be shown (each is logged); 0 unless
            the database holds a row this version cannot read
          default: 0
      type: object
      required:
      - missions
      - next_cursor
      title: MissionPage
      examples:
      - missions:
        - causes: []
          created_at: '2025-01-02T03:04:05.000Z'
          deadline_at: '2025-01-02T03:07:05.000Z'
          deadline_s: 180
          disturbances:
          - ahead_m: 3
            at_s: 20
            depth_m: 0.5
            lifetime_s: 8
            width_m: 1
          id: m-3f2a9c1b7d40
          lateness_s: 0.0
          leg: 1
          legs:
          - distance_m: 70.71
            duration_s: 60
            end:
              theta: 0
              x: 50
              y: 50
            index: 1
            planned_end_at: '2025-01-02T03:05:05.000Z'
            planned_end_s: 60
            planned_start_at: '2025-01-02T03:04:05.000Z'
            planned_start_s: 0
            start:
              theta: 0
              x: 0
              y: 0
            t_min_max_s: 40.1
            t_min_s: 55.88
          margin_s: 48.2
          margin_start_s: 48.2
          policy: asap
          predicted_end_at: '2025-01-02T03:07:05.000Z'
          predicted_lateness_s: 0.0
          predicted_start_at: '2025-01-02T03:04:05.000Z'
          robot_id: amr-1
          start:
            theta: 0
            x: 0
            y: 0
          started_at: '2025-01-02T03:04:05.000Z'
          status: running
          t_s: 0.0
          waypoints:
          - duration_s: 60
            theta: 0
            x: 50
            y: 50
          - duration_s: 60
            theta: 0
            x: 90
            y: 0
          - duration_s: 60
            theta: 0
            x: 150
            y: 1
        skipped: 0
    MissionPublic:
      properties:
        id:
          type: string
          title: Id
        robot_id:
          type: string
          title: Robot Id
        status:
          type: string
          enum:
          - queued
          - running
          - completed
          - cancelled
          - failed
          - interrupted
          title: Status
        policy:
          type: string
          title: Policy
        start:
          $ref: '#/components/schemas/Pose'
        waypoints:
          items:
            additionalProperties:
              type: number
            type: object
          type: array
          title: Waypoints
        disturbances:
          items:
            additionalProperties: true
            type: object
          type: array
          title: Disturbances
        legs:
          items:
            $ref: '#/components/schemas/LegPublic'
          type: array
          title: Legs
        due_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Due At
          description: 'ISO 8601 UTC: the due time given, if any'
        deadline_s:
          type: number
          title: Deadline S
          description: '[s] the deadline, since the start (the predicted start while queued)'
        deadline_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Deadline At
          description: 'ISO 8601: the deadline, absolute: due_at, or the predicted start at submit plus
            the legs'' durations; fixed at submit, it never moves'
        predicted_start_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Predicted Start At
          description: 'ISO 8601: predicted while queued; the start once started (null if never)'
        predicted_end_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Predicted End At
          description: 'ISO 8601: predicted while queued or running; the end once ended'
        margin_start_s:
          type: number
          title: Margin Start S
          description: '[s] the margin at the start (predicted while queued)'
        margin_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Margin S
          description: '[s] deadline − (earliest end at the max limits): predicted from the predicted
            start while queued, live while running, final once ended'
        predicted_lateness_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Predicted Lateness S
          description: '[s] max(0, −margin_s) while queued or running; the final lateness once completed'
        lateness_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Lateness S
          description: '[s] against the deadline: final once ended (0 when on time); predicted while running;
            null while queued (see predicted_lateness_s)'
        causes:
          items:
            $ref: '#/components/schemas/CausePublic'
          type: array
          title: Causes
          description: a completed mission's lateness split by cause (the shares sum to lateness_s); empty
            before
        leg:
          anyOf:
          - type: integer
          - type: 'null'
          title: Leg
          description: the current leg, from 1
        t_s:
          anyOf:
          - type: number
          - type: 'null'
          title: T S
          description: '[s] sim time since start, latest known'
        created_at:
          type: string
          title: Created At
        start_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Start At
        started_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Started At
        ended_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Ended At
        reason:
          anyOf:
          - type: string
          - type: 'null'
          title: Reason
          description: why it failed, was cancelled or interrupted
      type: object
      required:
      - id
      - robot_id
      - status
      - policy
      - start
      - waypoints
      - disturbances
      - legs
      - due_at
      - deadline_s
      - deadline_at
      - predicted_start_at
      - predicted_end_at
      - margin_start_s
      - margin_s
      - predicted_lateness_s
      - lateness_s
      - causes
      - created_at
      - start_at
      - started_at
      - ended_at
      - reason
      title: MissionPublic
      examples:
      - causes: []
        created_at: '2025-01-02T03:04:05.000Z'
        deadline_at: '2025-01-02T03:07:05.000Z'
        deadline_s: 180
        disturbances:
        - ahead_m: 3
          at_s: 20
          depth_m: 0.5
          lifetime_s: 8
          width_m: 1
        id: m-3f2a9c1b7d40
        lateness_s: 0.0
        leg: 1
        legs:
        - distance_m: 70.71
          duration_s: 60
          end:
            theta: 0
            x: 50
            y: 50
          index: 1
          planned_end_at: '2025-01-02T03:05:05.000Z'
          planned_end_s: 60
          planned_start_at: '2025-01-02T03:04:05.000Z'
          planned_start_s: 0
          start:
            theta: 0
            x: 0
            y: 0
          t_min_max_s: 40.1
          t_min_s: 55.88
        margin_s: 48.2
        margin_start_s: 48.2
        policy: asap
        predicted_end_at: '2025-01-02T03:07:05.000Z'
        predicted_lateness_s: 0.0
        predicted_start_at: '2025-01-02T03:04:05.000Z'
        robot_id: amr-1
        start:
          theta: 0
          x: 0
          y: 0
        started_at: '2025-01-02T03:04:05.000Z'
        status: running
        t_s: 0.0
        waypoints:
        - duration_s: 60
          theta: 0
          x: 50
          y: 50
        - duration_s: 60
          theta: 0
          x: 90
          y: 0
        - duration_s: 60
          theta: 0
          x: 150
          y: 1
    MissionTrace:
      properties:
        mission_id:
          type: string
          title: Mission Id
        samples:
          items:
            $ref: '#/components/schemas/TraceSample'
          type: array
          title: Samples
          description: in time order, at the history rate (2 Hz of sim time) and at every event
      type: object
      required:
      - mission_id
      - samples
      title: MissionTrace
    MissionWhatIf:
      properties:
        dry_run:
          type: boolean
          const: true
          title: Dry Run
          description: 'always true: nothing was stored or queued'
          default: true
        robot_id:
          type: string
          title: Robot Id
          description: the robot it would be queued on
        policy:
          type: string
          title: Policy
        start:
          $ref: '#/components/schemas/Pose'
          description: 'where it would start: where the robot''s queue ends'
        waypoints:
          items:
            additionalProperties:
              type: number
            type: object
          type: array
          title: Waypoints
        disturbances:
          items:
            additionalProperties: true
            type: object
          type: array
          title: Disturbances
        legs:
          items:
            $ref: '#/components/schemas/LegPublic'
          type: array
          title: Legs
        due_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Due At
        deadline_s:
          type: number
          title: Deadline S
          description: '[s] the deadline, since its predicted start'
        deadline_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Deadline At
        predicted_start_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Predicted Start At
        predicted_end_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Predicted End At
        margin_start_s:
          type: number
          title: Margin Start S
        margin_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Margin S
        predicted_lateness_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Predicted Lateness S
        start_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Start At
        forecast:
          $ref: '#/components/schemas/ForecastPublic'
        dispatch:
          anyOf:
          - $ref: '#/components/schemas/DispatchPublic'
          - type: 'null'
      type: object
      required:
      - robot_id
      - policy
      - start
      - waypoints
      - disturbances
      - legs
      - due_at
      - deadline_s
      - deadline_at
      - predicted_start_at
      - predicted_end_at
      - margin_start_s
      - margin_s
      - predicted_lateness_s
      - start_at
      - forecast
      - dispatch
      title: MissionWhatIf
      description: 'The answer of a dry run: what the 201 would say, with nothing stored or queued.'
      examples:
      - deadline_at: '2025-01-02T03:07:05.000Z'
        deadline_s: 180
        disturbances:
        - ahead_m: 3
          at_s: 20
          depth_m: 0.5
          lifetime_s: 8
          width_m: 1
        dry_run: true
        forecast:
          lateness_p50_s: 0.0
          lateness_p90_s: 4.8
          p_late: 0.12
          samples: 1000
        legs:
        - distance_m: 70.71
          duration_s: 60
          end:
            theta: 0
            x: 50
            y: 50
          index: 1
          planned_end_at: '2025-01-02T03:05:05.000Z'
          planned_end_s: 60
          planned_start_at: '2025-01-02T03:04:05.000Z'
          planned_start_s: 0
          start:
            theta: 0
            x: 0
            y: 0
          t_min_max_s: 40.1
          t_min_s: 55.88
        margin_s: 48.2
        margin_start_s: 48.2
        policy: asap
        predicted_end_at: '2025-01-02T03:07:05.000Z'
        predicted_lateness_s: 0.0
        predicted_start_at: '2025-01-02T03:04:05.000Z'
        robot_id: amr-1
        start:
          theta: 0
          x: 0
          y: 0
        waypoints:
        - duration_s: 60
          theta: 0
          x: 50
          y: 50
        - duration_s: 60
          theta: 0
          x: 90
          y: 0
        - duration_s: 60
          theta: 0
          x: 150
          y: 1
    ObstacleCreate:
      oneOf:
      - properties:
          x:
            type: number
          y:
            type: number
          robot_id:
            type: 'null'
          ahead_m:
            type: 'null'
        required:
        - x
        - y
        title: At a point
      - properties:
          robot_id:
            type: string
          ahead_m:
            type: number
          x:
            type: 'null'
          y:
            type: 'null'
        required:
        - robot_id
        - ahead_m
        title: Ahead of a robot
      properties:
        x:
          anyOf:
          - type: number
            maximum: 160.0
            minimum: -10.0
          - type: 'null'
          title: X
          description: 'on the map ''paper'': from -10 to 160'
        y:
          anyOf:
          - type: number
            maximum: 62.0
            minimum: -12.0
          - type: 'null'
          title: Y
          description: 'on the map ''paper'': from -12 to 62'
        yaw:
          type: number
          maximum: 1000.0
          minimum: -1000.0
          title: Yaw
          description: '[rad] orientation of its depth axis'
          default: 0.0
        robot_id:
          anyOf:
          - type: string
            maxLength: 64
            minLength: 1
            pattern: ^[A-Za-z0-9][A-Za-z0-9_.-]*$
            description: Letters, digits, `_`, `.` and `-`, starting with a letter or digit.
            examples:
            - amr-1
          - type: 'null'
          title: Robot Id
        ahead_m:
          anyOf:
          - type: number
            maximum: 100.0
            exclusiveMinimum: 0.0
          - type: 'null'
          title: Ahead M
          description: '[m] ahead of the robot'
        offset_m:
          type: number
          maximum: 100.0
          minimum: -100.0
          title: Offset M
          description: '[m] to the left of the path'
          default: 0.0
        width_m:
          type: number
          maximum: 20.0
          exclusiveMinimum: 0.0
          title: Width M
          description: '[m] across the path'
          default: 1.0
        depth_m:
          type: number
          maximum: 20.0
          exclusiveMinimum: 0.0
          title: Depth M
          description: '[m] along the path'
          default: 0.5
        lifetime_s:
          anyOf:
          - type: number
            maximum: 1000000.0
            minimum: 1.0
          - type: 'null'
          title: Lifetime S
          description: '[s], at least 1 (one there for less is gone before a robot could do anything about
            it); null: until removed'
      additionalProperties: false
      type: object
      title: ObstacleCreate
      description: At (`x`, `y`), or `ahead_m` ahead of robot `robot_id` on its path.
      examples:
      - ahead_m: 3
        depth_m: 0.5
        robot_id: amr-1
        width_m: 1
      - depth_m: 1
        lifetime_s: 30
        width_m: 1
        x: 20
        y: 20
    ObstacleModelPublic:
      properties:
        map:
          type: string
          title: Map
        zone_m:
          type: number
          title: Zone M
          description: '[m] side of a zone (square cells from the map''s lower-left corner)'
        prior:
          $ref: '#/components/schemas/PriorPublic'
        enough_weight:
          type: number
          title: Enough Weight
        zones:
          items:
            $ref: '#/components/schemas/ZonePublic'
          type: array
          title: Zones
          description: row by row, from the bottom
      type: object
      required:
      - map
      - zone_m
      - prior
      - enough_weight
      - zones
      title: ObstacleModelPublic
    ObstaclePublic:
      properties:
        id:
          type: string
          title: Id
        x:
          type: number
          title: X
        y:
          type: number
          title: Y
        yaw:
          type: number
          title: Yaw
        width_m:
          type: number
          title: Width M
        depth_m:
          type: number
          title: Depth M
        lifetime_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Lifetime S
        appeared_at:
          type: string
          title: Appeared At
        robot_id:
          anyOf:
          - type: string
          - type: 'null'
          title: Robot Id
          description: the robot it was dropped ahead of
      type: object
      required:
      - id
      - x
      - y
      - yaw
      - width_m
      - depth_m
      - lifetime_s
      - appeared_at
      title: ObstaclePublic
      examples:
      - appeared_at: '2025-01-02T03:04:05.000Z'
        depth_m: 0.5
        id: o-1a2b3c4d
        robot_id: amr-1
        width_m: 1.0
        x: 20.0
        y: 20.0
        yaw: 0.7854
    OtherCauses:
      properties:
        causes:
          type: integer
          title: Causes
          description: how many distinct causes are not listed
        missions:
          type: integer
          title: Missions
          description: their entries summed (a completed mission each)
        lateness_share_s:
          type: number
          title: Lateness Share S
          description: '[s] their shares of the lateness, summed'
        delay_s:
          type: number
          title: Delay S
          description: '[s] their delays, summed'
      type: object
      required:
      - causes
      - missions
      - lateness_share_s
      - delay_s
      title: OtherCauses
      description: 'The causes not listed in `by_cause`, summed: with them the shares sum to the

        window''s lateness.'
    Pose:
      properties:
        x:
          type: number
          title: X
          description: '[m]'
        y:
          type: number
          title: Y
          description: '[m]'
        theta:
          type: number
          title: Theta
          description: '[rad]'
      type: object
      required:
      - x
      - y
      - theta
      title: Pose
    PoseIn:
      properties:
        x:
          type: number
          maximum: 160.0
          minimum: -10.0
          title: X
          description: '[m] world frame; on the map ''paper'': from -10 to 160'
        y:
          type: number
          maximum: 62.0
          minimum: -12.0
          title: Y
          description: '[m] world frame; on the map ''paper'': from -12 to 62'
        theta:
          type: number
          maximum: 1000.0
          minimum: -1000.0
          title: Theta
          description: '[rad] heading of the robot''s x axis'
          default: 0.0
      additionalProperties: false
      type: object
      required:
      - x
      - y
      title: PoseIn
    PriorPublic:
      properties:
        rate_per_m:
          type: number
          title: Rate Per M
          description: '[1/m] population mean: obstacles per metre of exposure'
        metres:
          type: number
          title: Metres
          description: '[m] how much exposure a zone''s prior rate is worth (fitted to the zones'' spread)'
        neighbour_metres:
          anyOf:
          - type: number
          - type: 'null'
          title: Neighbour Metres
          description: '[m] how much exposure the population mean is worth against the neighbouring zones''
            history in a zone''s prior rate (null: the neighbours do not move it)'
        blocking_median_s:
          type: number
          title: Blocking Median S
          description: '[s] the fab''s blocking time (every zone''s waits and the paper''s): median'
        blocking_sigma:
          type: number
          title: Blocking Sigma
          description: its log standard deviation
        weight:
          type: number
          title: Weight
          description: how many observed waits the fab's blocking time is worth in a zone's (fitted to
            the zones' spread)
      type: object
      required:
      - rate_per_m
      - metres
      - blocking_median_s
      - blocking_sigma
      - weight
      title: PriorPublic
      description: 'What a zone without history is believed to be like: the population fitted to every

        zone''s history (empirical Bayes), anchored on the paper''s scenarios.'
    Problem:
      properties:
        detail:
          type: string
          title: Detail
      type: object
      required:
      - detail
      title: Problem
      description: 'The body of a 4xx other than 422: one sentence saying what is wrong.'
      examples:
      - detail: There is no robot 'amr-9'.
    Readiness:
      properties:
        status:
          type: string
          enum:
          - ready
          - not_ready
          title: Status
        reasons:
          items:
            type: string
          type: array
          title: Reasons
          description: why it is not ready, one sentence each; empty if it is
        store:
          type: boolean
          title: Store
          description: the history's writer thread runs and its database answers
        workers_ready:
          type: integer
          title: Workers Ready
          description: worker processes up and running their robots
        workers:
          type: integer
          title: Workers
          description: worker processes the service runs
      type: object
      required:
      - status
      - reasons
      - store
      - workers_ready
      - workers
      title: Readiness
      description: 'Whether the service can take work now: the store''s writer runs (its database

        answering) and every worker is up (alive and heard from since it last started), and

        the service is not stopping.'
      examples:
      - reasons: []
        status: ready
        store: true
        workers: 2
        workers_ready: 2
      - reasons:
        - 'Worker 1 was restarted and has not reported yet (its robots are being restored from their checkpoints):
          ask again in a moment.'
        status: not_ready
        store: true
        workers: 2
        workers_ready: 1
    ReliabilityBin:
      properties:
        p_low:
          type: number
          title: P Low
          description: the bin's lowest forecast P(late) (included)
        p_high:
          type: number
          title: P High
          description: its highest (excluded; 1 is in the last bin)
        n:
          type: integer
          title: N
          description: judged missions whose forecast P(late) fell in the bin
        mean_p_late:
          anyOf:
          - type: number
          - type: 'null'
          title: Mean P Late
          description: their mean forecast P(late); null when n is 0
        late_share:
          anyOf:
          - type: number
          - type: 'null'
          title: Late Share
          description: the share of them that ended late; null when n is 0
      type: object
      required:
      - p_low
      - p_high
      - n
      - mean_p_late
      - late_share
      title: ReliabilityBin
    RobotCreate:
      properties:
        id:
          type: string
          maxLength: 64
          minLength: 1
          pattern: ^[A-Za-z0-9][A-Za-z0-9_.-]*$
          title: Id
          description: Letters, digits, `_`, `.` and `-`, starting with a letter or digit.
          examples:
          - amr-1
        pose:
          $ref: '#/components/schemas/PoseIn'
          description: where it stands; a VDA 5050 vehicle's own reports replace it
        source:
          type: string
          enum:
          - sim
          - vda5050
          title: Source
          description: 'sim: ontime simulates it; vda5050: a vehicle over MQTT'
          default: sim
        vehicle:
          anyOf:
          - $ref: '#/components/schemas/VehicleIn'
          - type: 'null'
          description: the VDA 5050 vehicle (with source vda5050 only)
      additionalProperties: false
      type: object
      required:
      - id
      - pose
      title: RobotCreate
      examples:
      - id: amr-1
        pose:
          theta: 0
          x: 0
          y: 0
      - id: agv-7
        pose:
          theta: 0
          x: 5
          y: 5
        source: vda5050
        vehicle:
          manufacturer: acme
          serial_number: agv-7
    RobotLateness:
      properties:
        robot_id:
          type: string
          title: Robot Id
        missions:
          type: integer
          title: Missions
          description: missions that ended in the window
        completed:
          type: integer
          title: Completed
        on_time:
          type: integer
          title: On Time
        late:
          type: integer
          title: Late
        mean_lateness_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Mean Lateness S
        p95_lateness_s:
          anyOf:
          - type: number
          - type: 'null'
          title: P95 Lateness S
        max_lateness_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Max Lateness S
        delay_by_cause_s:
          additionalProperties:
            type: number
          type: object
          title: Delay By Cause S
          description: '[s] total delay caused by obstacles, by the action taken (bypass, wait)'
        lateness_by_kind_s:
          additionalProperties:
            type: number
          type: object
          title: Lateness By Kind S
          description: '[s] the completed missions'' lateness by kind of cause (obstacle, robot, queue,
            start, unknown); it sums to their lateness. Each cause by name: GET /history/lateness/causes?robot_id='
      type: object
      required:
      - robot_id
      - missions
      - completed
      - on_time
      - late
      - mean_lateness_s
      - p95_lateness_s
      - max_lateness_s
      - delay_by_cause_s
      - lateness_by_kind_s
      title: RobotLateness
    RobotPublic:
      properties:
        id:
          type: string
          title: Id
        pose:
          $ref: '#/components/schemas/Pose'
        velocity:
          $ref: '#/components/schemas/Velocity'
        speed_mps:
          type: number
          title: Speed Mps
          description: '[m/s] estimated ground speed'
        v_ref_mps:
          anyOf:
          - type: number
          - type: 'null'
          title: V Ref Mps
          description: '[m/s] reference speed of the profile'
        mode:
          type: string
          enum:
          - idle
          - following
          - recovering
          - stopping
          - waiting
          - bypassing
          - yielding
          - done
          title: Mode
        mission_id:
          anyOf:
          - type: string
          - type: 'null'
          title: Mission Id
          description: the running mission, if any
        leg:
          anyOf:
          - type: integer
          - type: 'null'
          title: Leg
          description: the current leg, from 1
        t_s:
          anyOf:
          - type: number
          - type: 'null'
          title: T S
          description: '[s] sim time since the mission started'
        margin_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Margin S
          description: '[s] compensable-delay margin: delay it can still absorb'
        lateness_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Lateness S
          description: '[s] current lateness behind the plan'
        worker:
          type: integer
          title: Worker
          description: 'index of the worker process that runs it (-1: none)'
        source:
          type: string
          enum:
          - sim
          - vda5050
          title: Source
          default: sim
        vehicle:
          anyOf:
          - $ref: '#/components/schemas/VehiclePublic'
          - type: 'null'
      type: object
      required:
      - id
      - pose
      - velocity
      - speed_mps
      - mode
      - mission_id
      - worker
      title: RobotPublic
      examples:
      - id: amr-1
        lateness_s: 0.0
        leg: 1
        margin_s: 11.2
        mission_id: m-3f2a9c1b7d40
        mode: following
        pose:
          theta: 0.0
          x: 12.31
          y: 12.02
        speed_mps: 1.29
        t_s: 17.5
        v_ref_mps: 1.3
        velocity:
          omega: 0.0
          vx: 0.92
          vy: 0.9
        worker: 0
    TraceSample:
      properties:
        t_s:
          anyOf:
          - type: number
          - type: 'null'
          title: T S
          description: '[s] since the mission started'
        time:
          type: string
          title: Time
        x:
          type: number
          title: X
          description: '[m] estimated'
        y:
          type: number
          title: Y
        theta:
          type: number
          title: Theta
        speed_mps:
          type: number
          title: Speed Mps
        v_ref_mps:
          anyOf:
          - type: number
          - type: 'null'
          title: V Ref Mps
          description: '[m/s] the reference speed (Fig. 5)'
        margin_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Margin S
          description: '[s] the margin (Fig. 7)'
        lateness_s:
          anyOf:
          - type: number
          - type: 'null'
          title: Lateness S
        mode:
          type: string
          title: Mode
        leg:
          anyOf:
          - type: integer
          - type: 'null'
          title: Leg
      type: object
      required:
      - t_s
      - time
      - x
      - y
      - theta
      - speed_mps
      - v_ref_mps
      - margin_s
      - lateness_s
      - mode
      - leg
      title: TraceSample
    ValidationError:
      properties:
        loc:
          items:
            anyOf:
            - type: string
            - type: integer
          type: array
          title: Location
        msg:
          type: string
          title: Message
        type:
          type: string
          title: Error Type
        input:
          title: Input
        ctx:
          type: object
          title: Context
      type: object
      required:
      - loc
      - msg
      - type
      title: ValidationError
    VehicleIn:
      properties:
        manufacturer:
          type: string
          maxLength: 64
          minLength: 1
          pattern: ^[^/#+\x00]+$
          title: Manufacturer
        serial_number:
          type: string
          maxLength: 64
          minLength: 1
          pattern: ^[^/#+\x00]+$
          title: Serial Number
      additionalProperties: false
      type: object
      required:
      - manufacturer
      - serial_number
      title: VehicleIn
    VehiclePublic:
      properties:
        manufacturer:
          type: string
          title: Manufacturer
        serial_number:
          type: string
          title: Serial Number
        connection:
          anyOf:
          - type: string
            enum:
            - ONLINE
            - OFFLINE
            - CONNECTIONBROKEN
          - type: 'null'
          title: Connection
          description: 'its last connection message (null: none yet)'
        stale:
          type: boolean
          title: Stale
          description: silent longer than its own stated interval
        limits_source:
          type: string
          enum:
          - factsheet
          - default
          title: Limits Source
          description: 'where its motion limits come from: its factsheet, or ontime''s max limits'
        speed_max_mps:
          type: number
          title: Speed Max Mps
          description: '[m/s]'
        acceleration_max_mps2:
          type: number
          title: Acceleration Max Mps2
          description: '[m/s²]'
        deceleration_max_mps2:
          type: number
          title: Deceleration Max Mps2
          description: '[m/s²]'
        order_id:
          anyOf:
          - type: string
          - type: 'null'
          title: Order Id
          description: the order of its running mission
        order_update_id:
          anyOf:
          - type: integer
          - type: 'null'
          title: Order Update Id
        order_header_id:
          anyOf:
          - type: integer
          - type: 'null'
          title: Order Header Id
          description: the headerId of that order
      type: object
      required:
      - manufacturer
      - serial_number
      - connection
      - stale
      - limits_source
      - speed_max_mps
      - acceleration_max_mps2
      - deceleration_max_mps2
      - order_id
      title: VehiclePublic
      description: A VDA 5050 vehicle as ontime follows it.
    Velocity:
      properties:
        vx:
          type: number
          title: Vx
          description: '[m/s]'
        vy:
          type: number
          title: Vy
          description: '[m/s]'
        omega:
          type: number
          title: Omega
          description: '[rad/s]'
      type: object
      required:
      - vx
      - vy
      - omega
      title: Velocity
      description: VDA 5050 naming, world frame.
    WaypointIn:
      properties:
        x:
          type: number
          maximum: 160.0
          minimum: -10.0
          title: X
          description: '[m]; on the map ''paper'': from -10 to 160'
        y:
          type: number
          maximum: 62.0
          minimum: -12.0
          title: Y
          description: '[m]; on the map ''paper'': from -12 to 62'
        theta:
          type: number
          maximum: 1000.0
          minimum: -1000.0
          title: Theta
          description: '[rad] heading at the waypoint'
        duration_s:
          type: number
          maximum: 7000.0
          exclusiveMinimum: 0.0
          title: Duration S
          description: '[s] planned duration of the leg that ends here'
      additionalProperties: false
      type: object
      required:
      - x
      - y
      - theta
      - duration_s
      title: WaypointIn
    WorkerHealth:
      properties:
        index:
          type: integer
          title: Index
        pid:
          anyOf:
          - type: integer
          - type: 'null'
          title: Pid
        alive:
          type: boolean
          title: Alive
        restarts:
          type: integer
          title: Restarts
        robots:
          items:
            type: string
          type: array
          title: Robots
        steps:
          type: integer
          title: Steps
          description: control periods stepped since the worker started
        late_steps:
          type: integer
          title: Late Steps
          description: control periods stepped more than one period late
        send_blocked_s:
          type: number
          title: Send Blocked S
          description: '[s] wall time the worker spent writing its records to the API process (long when
            the API reads them too slowly)'
          default: 0.0
      type: object
      required:
      - index
      - pid
      - alive
      - restarts
      - robots
      - steps
      - late_steps
      title: WorkerHealth
    ZoneLateness:
      properties:
        zone:
          anyOf:
          - type: string
          - type: 'null'
          title: Zone
          description: 'the fixture nearest to where the delays happened (null: a map without)'
        missions:
          type: integer
          title: Missions
        lateness_share_s:
          type: number
          title: Lateness Share S
        delay_s:
          type: number
          title: Delay S
        causes:
          additionalProperties:
            type: number
          type: object
          title: Causes
          description: '[s] lateness share by kind of cause'
      type: object
      required:
      - zone
      - missions
      - lateness_share_s
      - delay_s
      - causes
      title: ZoneLateness
    ZonePublic:
      properties:
        id:
          type: string
          title: Id
          description: 'z<col>-<row>: column from the left, row from the bottom'
        x0:
          type: number
          title: X0
          description: '[m] lower-left corner'
        y0:
          type: number
          title: Y0
        x1:
          type: number
          title: X1
          description: '[m] upper-right corner'
        y1:
          type: number
          title: Y1
        metres:
          type: number
          title: Metres
          description: '[m] exposure there: the completed missions'' travel where an obstacle could have
            been met'
        obstacles:
          type: integer
          title: Obstacles
          description: 'obstacles met there, one by one (robots aside): a cluster is several'
        waits:
          type: integer
          title: Waits
          description: of them, waits whose blocking time was observed
        rate_per_m:
          type: number
          title: Rate Per M
          description: '[1/m] obstacles per metre, prior and history'
        blocking_p50_s:
          type: number
          title: Blocking P50 S
          description: '[s] median blocking time, prior and history'
        blocking_p90_s:
          type: number
          title: Blocking P90 S
          description: '[s] 90th percentile of the blocking time'
        history_weight:
          type: number
          title: History Weight
          description: 'the history''s share of the model, 0 to 1: the lower of rate and blocking'
        enough:
          type: boolean
          title: Enough
          description: 'the zone''s own history outweighs its prior (history_weight >= enough_weight);
            shown only: the model blends prior and history smoothly'
      type: object
      required:
      - id
      - x0
      - y0
      - x1
      - y1
      - metres
      - obstacles
      - waits
      - rate_per_m
      - blocking_p50_s
      - blocking_p90_s
      - history_weight
      - enough
      title: ZonePublic
  securitySchemes:
    HTTPBearer:
      type: http
      description: 'With ONTIME_TOKEN set, every route but /healthz and /readyz requires a token: ONTIME_TOKEN,
        or ONTIME_READ_TOKEN for the reads and the streams (a browser signed in at /dashboard/?token=
        carries it in a cookie for the reads); a missing or wrong one gets 401. Without ONTIME_TOKEN the
        service reads no token: every caller may read and write, and no route answers 401. This document
        describes the service without ONTIME_TOKEN; the service''s own /openapi.json describes it as it
        runs.'
      scheme: bearer
