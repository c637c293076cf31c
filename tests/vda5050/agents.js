// Starts N virtual VDA 5050 vehicles (vda-5050-lib's AgvController driving its
// VirtualAgvAdapter) on one MQTT broker, each with the factsheet the tests choose.
//
// usage: node agents.js CONFIG.json
//   {"brokerUrl": "mqtt://127.0.0.1:1883", "interfaceName": "uagv", "manufacturer": "acme",
//    "vehicles": [{"serialNumber": "agv-1", "x": 0, "y": 0, "theta": 0, "mapId": "paper"}],
//    (a vehicle may give its own "speedMps", its speed and its factsheet's speedMax)
//    "speedMps": 1.8, "accelerationMax": 0.5, "decelerationMax": 0.5,
//    "stateIntervalMs": 1000, "visualizationIntervalMs": 200}
//
// Prints "ready <serialNumber>" once a vehicle is online, then runs until SIGTERM or SIGINT,
// when each vehicle says OFFLINE and disconnects. SIGKILL leaves the broker to publish the
// vehicles' last will (CONNECTIONBROKEN).
"use strict";

const fs = require("fs");
const { AgvController, VirtualAgvAdapter } = require("vda-5050-lib");

function factsheet(config) {
    const stateS = config.stateIntervalMs / 1000;
    const visualizationS = config.visualizationIntervalMs / 1000;
    return {
        typeSpecification: {
            seriesName: "virtual",
            seriesDescription: "vda-5050-lib VirtualAgvAdapter",
            agvKinematic: "OMNI",
            agvClass: "CARRIER",
            maxLoadMass: 100,
            localizationTypes: ["NATURAL"],
            navigationTypes: ["AUTONOMOUS"],
        },
        physicalParameters: {
            speedMin: 0.0,
            speedMax: config.speedMps,
            accelerationMax: config.accelerationMax,
            decelerationMax: config.decelerationMax,
            heightMax: 0.5,
            width: 0.56,
            length: 0.73,
        },
        protocolLimits: {
            maxStringLens: {},
            maxArrayLens: {},
            timing: {
                minOrderInterval: 0.1,
                minStateInterval: 0.1,
                defaultStateInterval: stateS,
                visualizationInterval: visualizationS,
            },
        },
        protocolFeatures: {
            optionalParameters: [],
            agvActions: [
                { actionType: "cancelOrder", actionScopes: ["INSTANT"] },
                { actionType: "startPause", actionScopes: ["INSTANT"] },
                { actionType: "stopPause", actionScopes: ["INSTANT"] },
                { actionType: "factsheetRequest", actionScopes: ["INSTANT"] },
                { actionType: "stateRequest", actionScopes: ["INSTANT"] },
            ],
        },
    };
}

async function main() {
    const config = JSON.parse(fs.readFileSync(process.argv[2], "utf8"));
    const controllers = [];
    for (const v of config.vehicles) {
        const own = { ...config, speedMps: v.speedMps ?? config.speedMps };
        const agvId = { manufacturer: config.manufacturer, serialNumber: v.serialNumber };
        const controller = new AgvController(
            agvId,
            {
                interfaceName: config.interfaceName,
                transport: { brokerUrl: config.brokerUrl },
                vdaVersion: "2.0.0",
            },
            {
                agvAdapterType: VirtualAgvAdapter,
                publishStateInterval: config.stateIntervalMs,
                publishVisualizationInterval: config.visualizationIntervalMs,
            },
            {
                initialPosition: {
                    mapId: v.mapId,
                    x: v.x,
                    y: v.y,
                    theta: v.theta,
                    lastNodeId: "start",
                },
                vehicleSpeed: own.speedMps,
                tickRate: 10,
            },
        );
        await controller.start();
        // the adapter attaches with an empty factsheet; ours replaces it (sent on request)
        controller.updateFactsheet(factsheet(own));
        controllers.push(controller);
        process.stdout.write(`ready ${v.serialNumber}\n`);
    }
    let stopping = false;
    const stop = async () => {
        if (stopping) {
            return;
        }
        stopping = true;
        for (const c of controllers) {
            await c.stop();
        }
        process.exit(0);
    };
    process.on("SIGTERM", stop);
    process.on("SIGINT", stop);
}

main().catch(err => {
    process.stderr.write(`${err.stack || err}\n`);
    process.exit(1);
});
